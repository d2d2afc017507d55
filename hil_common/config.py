"""Validated access to TOML configuration files.

Every config in ``configs/`` is read through :class:`Table`, which checks types, signs and
presence key by key and remembers which keys were read, so that :meth:`Table.finish` can
refuse unknown keys. Every failure is a :class:`ConfigError` whose message names the file
and the dotted key, e.g. ``configs/robots/scara.toml: dynamics.link_mass_kg: expected 4
numbers, got 3``.
"""

from __future__ import annotations

import math
import sys
import tomllib
from pathlib import Path
from typing import Any, Sequence

_NUMBER = (int, float)


class ConfigError(ValueError):
    """A configuration file is unreadable or holds a wrong, missing or unknown key.

    Parameters
    ----------
    path
        The file the error is in.
    key
        Dotted key path inside the file (empty for file-level errors).
    message
        What is wrong, in one line.
    """

    def __init__(self, path: str | Path, key: str, message: str) -> None:
        self.path = str(path)
        self.key = key
        self.message = message
        where = f"{self.path}: {key}" if key else self.path
        super().__init__(one_line(f"{where}: {message}"))


def one_line(text: str) -> str:
    """``text`` with line breaks and other control characters escaped (``\\n``), so that an error
    built from a file's keys and values stays one line."""
    return text if text.isprintable() else "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)


def config_file(kind: str, name_or_path: str | Path) -> Path:
    """Resolve a config name to ``configs/<kind>/<name>.toml`` (``$HIL_CONFIG_DIR`` or the
    repository's); a path (ending in ``.toml``, or an existing file) passes through."""
    from hil_common import CONFIG_DIR

    candidate = Path(name_or_path)
    if candidate.suffix == ".toml" or exists(candidate):
        return candidate
    return CONFIG_DIR / kind / f"{name_or_path}.toml"


def exists(path: Path) -> bool:
    """Whether ``path`` exists; False also for a name the system refuses (too long, say), which
    :func:`load_toml` then reports."""
    try:
        return path.exists()
    except OSError:
        return False


def load_toml(path: str | Path) -> "Table":
    """Read a TOML file and return its top-level table.

    Raises
    ------
    ConfigError
        When the file is missing, unreadable or not valid TOML.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(path, "", "no such file") from None
    except OSError as error:
        raise ConfigError(path, "", f"cannot read: {error.strerror}") from None
    except ValueError as error:  # a NUL in the path
        raise ConfigError(path, "", f"cannot read: {error}") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except UnicodeDecodeError as error:
        raise ConfigError(path, "", f"invalid TOML: not UTF-8 text (byte {error.start})") from None
    except tomllib.TOMLDecodeError as error:
        raise ConfigError(path, "", f"invalid TOML: {error}") from None
    except ValueError:  # an integer of more digits than int() converts
        raise ConfigError(
            path, "", f"invalid TOML: an integer of more than {sys.get_int_max_str_digits()} digits"
        ) from None
    except RecursionError:
        raise ConfigError(path, "", "invalid TOML: arrays or tables nested too deeply") from None
    return Table(data, path)


def _is_number(value: Any) -> bool:
    return isinstance(value, _NUMBER) and not isinstance(value, bool)


class Table:
    """One TOML table, read key by key with validation.

    Parameters
    ----------
    data
        The parsed table.
    path
        The file it came from (for error messages).
    prefix
        Dotted key path of this table inside the file ('' for the top level).
    """

    def __init__(self, data: dict[str, Any], path: str | Path, prefix: str = "") -> None:
        self.data = data
        self.path = Path(path)
        self.prefix = prefix
        self._read: set[str] = set()

    # -- helpers -----------------------------------------------------------------------
    def key_path(self, key: str) -> str:
        """Dotted path of ``key`` inside the file."""
        return f"{self.prefix}.{key}" if self.prefix else key

    def error(self, key: str, message: str) -> ConfigError:
        """A :class:`ConfigError` for ``key`` of this table."""
        return ConfigError(self.path, self.key_path(key), message)

    def has(self, key: str) -> bool:
        """Whether ``key`` is present."""
        return key in self.data

    def keys(self) -> list[str]:
        """The keys present in this table, in file order."""
        return list(self.data)

    def _get(self, key: str, default: Any) -> Any:
        self._read.add(key)
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            raise self.error(key, "missing key")
        return default

    # -- scalars -----------------------------------------------------------------------
    def number(
        self,
        key: str,
        default: Any = None,
        *,
        positive: bool = False,
        non_negative: bool = False,
    ) -> float:
        """A finite number, optionally required to be > 0 or >= 0.

        ``default=None`` means the key is required.
        """
        value = self._get(key, _MISSING if default is None else default)
        return self._check_number(key, value, positive, non_negative)

    def _check_number(
        self, key: str, value: Any, positive: bool, non_negative: bool, index: int | None = None
    ) -> float:
        where = key if index is None else f"{key}[{index}]"
        if not _is_number(value):
            raise self.error(where, f"expected a number, got {type(value).__name__} {value!r}")
        try:
            number = float(value)
        except OverflowError:  # an integer beyond the float range
            raise self.error(where, f"expected a finite number, got an integer of {value.bit_length()} bits") from None
        if not math.isfinite(number):
            raise self.error(where, f"expected a finite number, got {number!r}")
        if positive and number <= 0.0:
            raise self.error(where, f"must be positive, got {number!r}")
        if non_negative and number < 0.0:
            raise self.error(where, f"must not be negative, got {number!r}")
        return number

    def integer(self, key: str, default: int | None = None, *, minimum: int | None = None) -> int:
        """An integer, optionally bounded below."""
        value = self._get(key, _MISSING if default is None else default)
        if not isinstance(value, int) or isinstance(value, bool):
            raise self.error(key, f"expected an integer, got {type(value).__name__} {value!r}")
        if minimum is not None and value < minimum:
            raise self.error(key, f"must be at least {minimum}, got {value}")
        return value

    def string(self, key: str, default: str | None = None, *, choices: Sequence[str] | None = None) -> str:
        """A string, optionally one of ``choices``."""
        value = self._get(key, _MISSING if default is None else default)
        if not isinstance(value, str):
            raise self.error(key, f"expected a string, got {type(value).__name__} {value!r}")
        if choices is not None and value not in choices:
            raise self.error(key, f"must be one of {', '.join(choices)}; got {value!r}")
        return value

    def boolean(self, key: str, default: bool | None = None) -> bool:
        """A boolean."""
        value = self._get(key, _MISSING if default is None else default)
        if not isinstance(value, bool):
            raise self.error(key, f"expected true or false, got {value!r}")
        return value

    def numbers(
        self,
        key: str,
        length: int | None = None,
        default: Sequence[float] | None = None,
        *,
        positive: bool = False,
        non_negative: bool = False,
    ) -> tuple[float, ...]:
        """A list of finite numbers, optionally of a fixed length."""
        value = self._get(key, _MISSING if default is None else list(default))
        if not isinstance(value, list):
            raise self.error(key, f"expected a list of numbers, got {type(value).__name__} {value!r}")
        if length is not None and len(value) != length:
            raise self.error(key, f"expected {length} numbers, got {len(value)}")
        return tuple(self._check_number(key, item, positive, non_negative, index) for index, item in enumerate(value))

    def number_rows(self, key: str, width: int | None = None) -> tuple[tuple[float, ...], ...]:
        """A list of equally long lists of finite numbers (a matrix, row by row)."""
        value = self._get(key, _MISSING)
        if not isinstance(value, list) or not value:
            raise self.error(key, "expected a non-empty list of lists of numbers")
        rows = []
        for row_index, row in enumerate(value):
            where = f"{key}[{row_index}]"
            if not isinstance(row, list):
                raise self.error(where, f"expected a list of numbers, got {row!r}")
            if width is not None and len(row) != width:
                raise self.error(where, f"expected {width} numbers, got {len(row)}")
            rows.append(tuple(self._check_number(where, item, False, False, i) for i, item in enumerate(row)))
        return tuple(rows)

    def strings(self, key: str, default: Sequence[str] | None = None) -> tuple[str, ...]:
        """A list of strings."""
        value = self._get(key, _MISSING if default is None else list(default))
        if not isinstance(value, list) or not all(isinstance(item, str) for item in value):
            raise self.error(key, f"expected a list of strings, got {value!r}")
        return tuple(value)

    def string_rows(self, key: str) -> tuple[tuple[str, ...], ...]:
        """A list of lists of strings (a table of labels, row by row)."""
        value = self._get(key, _MISSING)
        if not isinstance(value, list) or not all(
            isinstance(row, list) and all(isinstance(item, str) for item in row) for row in value
        ):
            raise self.error(key, f"expected a list of lists of strings, got {value!r}")
        return tuple(tuple(row) for row in value)

    # -- nesting -----------------------------------------------------------------------
    def table(self, key: str, *, optional: bool = False) -> "Table":
        """A sub-table. With ``optional=True`` a missing key gives an empty table."""
        value = self._get(key, {} if optional else _MISSING)
        if not isinstance(value, dict):
            raise self.error(key, f"expected a table, got {type(value).__name__}")
        return Table(value, self.path, self.key_path(key))

    def tables(self, key: str) -> list["Table"]:
        """A non-empty array of tables (``[[key]]`` in TOML), each read like :meth:`table`."""
        value = self._get(key, _MISSING)
        if not isinstance(value, list) or not value or not all(isinstance(item, dict) for item in value):
            raise self.error(key, "expected one or more [[" + key + "]] tables")
        return [Table(item, self.path, f"{self.key_path(key)}[{index}]") for index, item in enumerate(value)]

    def finish(self) -> None:
        """Refuse any key that was never read (a typo or an unsupported option)."""
        unknown = [key for key in self.data if key not in self._read]
        if unknown:
            raise self.error(unknown[0], "unknown key")

    def path_relative(self, key: str, default: str | None = None) -> Path:
        """A path string; a relative path is taken relative to this file's directory."""
        raw = Path(self.string(key, default))
        return raw if raw.is_absolute() else self.path.parent / raw


class _Missing:
    def __repr__(self) -> str:
        return "<missing>"


_MISSING: Any = _Missing()
