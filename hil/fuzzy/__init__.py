"""Fuzzy inference for the controllers: membership functions, Takagi–Sugeno systems, the fuzzy
matrix maps of paper 000 and the sectorial fuzzy controller of paper 001.

Pure numpy/stdlib; configuration is read through :mod:`hil_common.config`.
"""

from hil.fuzzy.maps import FuzzyMatrixMap, Workspace, dumps_map, load_map, to_polar, write_map
from hil.fuzzy.membership import (
    MembershipParamError,
    gbellmf,
    gbellmf_array,
    trapmf,
    trapmf_array,
    trimf,
    trimf_array,
    validate_params,
)
from hil.fuzzy.sectorial import SectorialFuzzy, load_sectorial, sectorial_mfs
from hil.fuzzy.takagi_sugeno import FuzzyDomainError, FuzzyInput, GenerationError, MembershipFunction, TakagiSugeno

__all__ = [
    "FuzzyDomainError",
    "FuzzyInput",
    "FuzzyMatrixMap",
    "GenerationError",
    "MembershipFunction",
    "MembershipParamError",
    "SectorialFuzzy",
    "TakagiSugeno",
    "Workspace",
    "dumps_map",
    "gbellmf",
    "gbellmf_array",
    "load_map",
    "load_sectorial",
    "sectorial_mfs",
    "to_polar",
    "trapmf",
    "trapmf_array",
    "trimf",
    "trimf_array",
    "validate_params",
    "write_map",
]
