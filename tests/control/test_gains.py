"""Tunable gains (hil.control.gains): what each law exposes, updates that apply, and updates
refused with a GainError naming the gain (NaN, ±inf, negative, zero where the law needs a
positive gain, wrong arity, unknown gain, bool, not a number), for the SCARA's pd, pd-mbt and
pd-fm-lowcost and the CICESE arm's pd-ff and sfc-ff."""

from __future__ import annotations

import math
from dataclasses import FrozenInstanceError

import pytest

from hil.control import load_controller
from hil.control.base import Controller
from hil.control.gains import GainError, gains_of, tunable_gains, with_gains
from hil.trajectories.base import Reference
from hil_common.robots import load_robot

ROBOT_OF = {"pd": "scara", "pd-mbt": "scara", "pd-fm-lowcost": "scara", "pd-ff": "cicese", "sfc-ff": "cicese"}

#: The gains of the controller files in configs/controllers/.
FILE_GAINS = {
    "pd": {"kp_n_per_m": 20000.0, "kd_ns_per_m": 200.0},
    "pd-mbt": {"kp_per_s": 100.0, "kd_ns_per_m": 200.0},
    "pd-fm-lowcost": {"kp_per_s": 100.0, "kd_ns_per_m": 200.0},
    "pd-ff": {"kp_nm_per_rad": [70.7137, 41.7283], "kv_nms_per_rad": [11.1162, 4.377]},
    "sfc-ff": {},
}


def controller(name: str) -> Controller:
    return load_controller(name, load_robot(ROBOT_OF[name]))


@pytest.mark.parametrize("name", sorted(FILE_GAINS))
def test_gains_of_gives_the_files_gains(name):
    gains = gains_of(controller(name))
    assert gains == FILE_GAINS[name]
    for value in gains.values():  # JSON-ready: floats, or lists of two floats
        assert isinstance(value, float) or (
            isinstance(value, list) and len(value) == 2 and all(isinstance(v, float) for v in value)
        )


def test_tunable_gains_say_arity_and_whether_zero_is_allowed():
    assert tunable_gains(controller("pd")) == {"kp_n_per_m": (1, False), "kd_ns_per_m": (1, True)}
    assert tunable_gains(controller("pd-mbt")) == {"kp_per_s": (1, False), "kd_ns_per_m": (1, False)}
    assert tunable_gains(controller("pd-fm-lowcost")) == tunable_gains(controller("pd-mbt"))
    assert tunable_gains(controller("pd-ff")) == {"kp_nm_per_rad": (2, False), "kv_nms_per_rad": (2, False)}
    assert tunable_gains(controller("sfc-ff")) == {}


APPLIED = [
    ("pd", {"kp_n_per_m": 15000}, {"kp_n_per_m": 15000.0, "kd_ns_per_m": 200.0}),
    ("pd", {"kd_ns_per_m": 0}, {"kp_n_per_m": 20000.0, "kd_ns_per_m": 0.0}),  # pure P is allowed
    ("pd", {"kp_n_per_m": 1e4, "kd_ns_per_m": 150.5}, {"kp_n_per_m": 1e4, "kd_ns_per_m": 150.5}),
    ("pd-mbt", {"kp_per_s": 50}, {"kp_per_s": 50.0, "kd_ns_per_m": 200.0}),
    ("pd-mbt", {"kd_ns_per_m": 1e-6}, {"kp_per_s": 100.0, "kd_ns_per_m": 1e-6}),
    ("pd-fm-lowcost", {"kp_per_s": 12, "kd_ns_per_m": 100}, {"kp_per_s": 12.0, "kd_ns_per_m": 100.0}),
    ("pd-ff", {"kp_nm_per_rad": [100, 50]}, {"kp_nm_per_rad": [100.0, 50.0], "kv_nms_per_rad": [11.1162, 4.377]}),
    ("pd-ff", {"kv_nms_per_rad": (5.0, 2)}, {"kp_nm_per_rad": [70.7137, 41.7283], "kv_nms_per_rad": [5.0, 2.0]}),
]


@pytest.mark.parametrize(("name", "updates", "expected"), APPLIED)
def test_with_gains_replaces_only_the_given_gains(name, updates, expected):
    before = controller(name)
    after = with_gains(before, updates)
    assert gains_of(after) == expected
    assert gains_of(before) == FILE_GAINS[name]  # the original is untouched
    assert (after.name, after.law, after.space, after.robot, after.maps) == (
        before.name,
        before.law,
        before.space,
        before.robot,
        before.maps,
    )
    for gain, value in updates.items():  # stored as floats: scalars, or tuples of two per-joint values
        stored = getattr(after.params, gain)
        assert stored == (tuple(float(v) for v in value) if isinstance(value, (list, tuple)) else float(value))


def test_new_gains_change_the_torque():
    before = controller("pd")
    after = with_gains(before, {"kp_n_per_m": 10000.0})
    q, dq = (0.5, 1.2), (0.0, 0.0)
    x = before.params.arm.forward_kinematics(q)
    ref = Reference((x[0] + 0.01, x[1]), (0.0, 0.0), (0.0, 0.0))  # 1 cm off in x, at rest: pure P action
    tau_before, _ = before.torque(q, dq, ref)
    tau_after, _ = after.torque(q, dq, ref)
    assert tau_after == pytest.approx((tau_before[0] / 2, tau_before[1] / 2), rel=1e-12)


def test_the_params_stay_frozen():
    after = with_gains(controller("pd-mbt"), {"kp_per_s": 50})
    with pytest.raises(FrozenInstanceError):
        after.params.kp_per_s = 1.0  # type: ignore[misc]


REFUSED = [
    # not finite
    ("pd", {"kp_n_per_m": math.nan}, "gain kp_n_per_m must be finite, got nan"),
    ("pd", {"kd_ns_per_m": math.inf}, "gain kd_ns_per_m must be finite, got inf"),
    ("pd-mbt", {"kp_per_s": -math.inf}, "gain kp_per_s must be finite, got -inf"),
    ("pd-fm-lowcost", {"kd_ns_per_m": math.nan}, "gain kd_ns_per_m must be finite"),
    ("pd-ff", {"kp_nm_per_rad": [100.0, math.nan]}, "gain kp_nm_per_rad must be finite, got nan"),
    ("pd-ff", {"kv_nms_per_rad": [math.inf, 1.0]}, "gain kv_nms_per_rad must be finite, got inf"),
    # a JSON integer beyond the float range (was an OverflowError out of math.isfinite)
    ("pd", {"kp_n_per_m": 10**400}, "gain kp_n_per_m must be finite, got an integer of 1329 bits"),
    ("pd-ff", {"kv_nms_per_rad": [1, -(10**400)]}, "gain kv_nms_per_rad must be finite, got an integer of"),
    # negative
    ("pd", {"kp_n_per_m": -1}, "gain kp_n_per_m must be positive, got -1"),
    ("pd", {"kd_ns_per_m": -0.5}, "gain kd_ns_per_m must be non-negative, got -0.5"),
    ("pd-mbt", {"kp_per_s": -100}, "gain kp_per_s must be positive, got -100"),
    ("pd-fm-lowcost", {"kp_per_s": -1e-9}, "gain kp_per_s must be positive"),
    ("pd-ff", {"kp_nm_per_rad": [100, -50]}, "gain kp_nm_per_rad must be positive, got -50"),
    # zero where the law needs a positive gain
    ("pd", {"kp_n_per_m": 0}, "gain kp_n_per_m must be positive, got 0"),
    ("pd-mbt", {"kd_ns_per_m": 0.0}, "gain kd_ns_per_m must be positive, got 0.0"),
    ("pd-fm-lowcost", {"kp_per_s": 0}, "gain kp_per_s must be positive, got 0"),
    ("pd-ff", {"kv_nms_per_rad": [0, 1]}, "gain kv_nms_per_rad must be positive, got 0"),
    # wrong arity
    ("pd", {"kp_n_per_m": [1000, 2000]}, "gain kp_n_per_m takes one number, got [1000, 2000]"),
    ("pd-mbt", {"kp_per_s": []}, "gain kp_per_s takes one number"),
    ("pd-ff", {"kp_nm_per_rad": 100}, "gain kp_nm_per_rad takes two numbers (one per joint), got 100"),
    ("pd-ff", {"kp_nm_per_rad": [1, 2, 3]}, "takes two numbers (one per joint)"),
    ("pd-ff", {"kv_nms_per_rad": [1]}, "takes two numbers (one per joint)"),
    # unknown gains (including another law's)
    ("pd", {"kp_per_s": 10}, "controller pd has no gain 'kp_per_s'; its gains are kp_n_per_m, kd_ns_per_m"),
    ("pd-mbt", {"kp_n_per_m": 10}, "controller pd-mbt has no gain 'kp_n_per_m'; its gains are kp_per_s, kd_ns_per_m"),
    ("pd-fm-lowcost", {"arm": 1}, "has no gain 'arm'"),
    ("pd-ff", {"kp_per_s": 10}, "controller pd-ff has no gain 'kp_per_s'; its gains are kp_nm_per_rad, kv_nms_per_rad"),
    # not numbers
    ("pd", {"kp_n_per_m": True}, "gain kp_n_per_m must be a number, got True"),
    ("pd-mbt", {"kp_per_s": False}, "must be a number, got False"),
    ("pd-ff", {"kp_nm_per_rad": [True, 1.0]}, "gain kp_nm_per_rad must be a number, got True"),
    ("pd", {"kp_n_per_m": "1000"}, "gain kp_n_per_m must be a number, got '1000'"),
    ("pd-mbt", {"kp_per_s": None}, "must be a number, got None"),
    ("pd-ff", {"kp_nm_per_rad": ["1", "2"]}, "must be a number, got '1'"),
    ("pd-mbt", {"kp_per_s": {"value": 1}}, "must be a number"),
    # not an object of gains
    ("pd", {}, "set-gains needs an object of gains"),
    ("pd-mbt", [("kp_per_s", 1)], "set-gains needs an object of gains"),
    ("pd-ff", None, "pd-ff has kp_nm_per_rad, kv_nms_per_rad"),
    # the sectorial fuzzy controller's tables are not tunable
    ("sfc-ff", {"kp_nm_per_rad": [1, 1]}, "controller sfc-ff has no tunable gains"),
    ("sfc-ff", {}, "controller sfc-ff has no tunable gains"),
]


@pytest.mark.parametrize(("name", "updates", "reason"), REFUSED)
def test_bad_gain_updates_are_refused_with_the_reason(name, updates, reason):
    before = controller(name)
    with pytest.raises(GainError) as caught:
        with_gains(before, updates)
    assert reason in str(caught.value)
    assert gains_of(before) == FILE_GAINS[name]


def test_one_bad_gain_refuses_the_whole_update():
    with pytest.raises(GainError, match="kd_ns_per_m"):
        with_gains(controller("pd-mbt"), {"kp_per_s": 50, "kd_ns_per_m": -1})


def test_a_gain_error_is_a_value_error():
    assert issubclass(GainError, ValueError)
