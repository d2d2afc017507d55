"""The 18 scenarios of ``hil faults run``, in the issue's order. Faults start at t = 0.5 s into
the task: cycle 500 at the SCARA's 1 kHz, 200 at the CICESE arm's 400 Hz
(:func:`hil.faults.scenarios.fault_cycle`); each one's figures are the SCARA's, its thresholds
derive from the rig."""

from __future__ import annotations

from hil.faults import process_scenarios as process
from hil.faults import scenarios as in_process
from hil.faults.scenarios import Scenario

SCENARIOS: tuple[Scenario, ...] = (
    Scenario(
        1,
        "controller-sigkill",
        "hil run SIGKILLed mid-move (two processes on a kernel CAN channel)",
        "drives' watchdog zeroes current, latches fault within its limit + one period",
        process.controller_killed,
        needs="kernel-can",
    ),
    Scenario(
        2,
        "commands-stop",
        "proxy drops every CURRENT_CMD from t = 0.5 s; SYNC, DRIVE_CONTROL pass",
        "watchdog trips on valid commands only: ≤ watchdog_s + one period",
        in_process.commands_stop,
    ),
    Scenario(
        3,
        "controller-sigstop",
        "hil run frozen with SIGSTOP mid-move (kernel CAN channel)",
        "as 1; after SIGCONT the drives stay disabled",
        process.controller_frozen,
        needs="kernel-can",
    ),
    Scenario(
        4,
        "encoder-burst-loss",
        "node 1's ENCODER lost in bursts of 4, 4, then 50",
        "short bursts held over; safe stop after 5 in a row",
        in_process.encoder_bursts,
    ),
    Scenario(
        5,
        "delayed-reordered",
        "node 1's ENCODER 150 ms late, node 2's reordered, every 100 cycles",
        "rejected by the SYNC counter, no velocity spike",
        in_process.delayed_reordered,
    ),
    Scenario(
        6,
        "duplicates",
        "every frame both ways duplicated for 300 cycles",
        "copies ignored; the result equals the fault-free run",
        in_process.duplicates,
    ),
    Scenario(
        7,
        "corrupted",
        "every other ENCODER of node 1 with 3 bits flipped",
        "rejected by CRC; fault after the bad-frame limit",
        in_process.corrupted,
    ),
    Scenario(
        8,
        "spoofed",
        "node 2's ENCODER under node 1's id; node 1's as node 3",
        "rejected (CRC, foreign node); result unchanged",
        in_process.spoofed,
    ),
    Scenario(
        9,
        "babbling",
        "a node babbles at 8 kHz on id 0x180",
        "bounded reads per cycle, rate-anomaly event; completes (or stops safely if starved)",
        in_process.babbling,
    ),
    Scenario(
        10,
        "encoder-wrap",
        "joint 1's 24-bit counter starts 1000 counts from its wrap",
        "continuous position, no velocity spike, result unchanged",
        in_process.wraparound,
    ),
    Scenario(
        11,
        "encoder-frozen",
        "joint 1's encoder freezes at t = 0.5 s while the arm moves",
        "plausibility fault (count still under net torque)",
        in_process.encoder_frozen,
    ),
    Scenario(
        12,
        "encoder-jump",
        "joint 2's count jumps by 3 × encoder_jump_rad (10 000 counts = 0.15 rad on the SCARA)",
        "fault in the same cycle",
        in_process.encoder_jump,
    ),
    Scenario(
        13,
        "drive-fault",
        "drive 1 trips its own protection at t = 0.5 s",
        "both axes zero current, disabled",
        in_process.drive_fault,
    ),
    Scenario(
        14,
        "controller-switch",
        "set-controller pd (pd-ff on the CICESE arm) mid-motion",
        "blended over switch_blend_s: no torque step beyond the stated bound",
        in_process.controller_switch,
    ),
    Scenario(
        15,
        "bad-law-output",
        "the law returns NaN, inf, 1e6 N·m from t = 0.5 s",
        "never on the bus: stopped before sending",
        in_process.bad_law_output,
    ),
    Scenario(
        16,
        "bus-off",
        "bus-off at t = 0.5 s (then repaired); error frames at 500/s",
        "stop commanding, fault, no automatic resume",
        in_process.bus_off,
    ),
    Scenario(
        17,
        "zenoh-link-lost",
        "the Zenoh router SIGKILLed mid-run",
        "continue: nothing blocks the loop; stop: into the hold",
        process.zenoh_link_lost,
    ),
    Scenario(
        18,
        "recorder-sigkill",
        "hil record SIGKILLed mid-run",
        "file reads back to its last chunk; the controller never noticed",
        process.recorder_killed,
    ),
)
