"""What a benchmark run measures: sizes, durations and the solvers of the closed loop."""

from __future__ import annotations

from dataclasses import dataclass

SETS = ("random", "real", "closed-loop", "ik", "scenarios", "cold-start", "bullet")
"""The test sets: random hierarchies, captured real problems, closed-loop runs, Alex IK, one
set per 3-D scenario of :attr:`BenchConfig.scenario_sets`, the cold start of ``wbqp run``
(:mod:`wbqp.bench.cold_start`), and the scenario on PyBullet with stage 1 at the paper's
2 ms (:mod:`wbqp.bench.bullet_loop`)."""

SCENARIO_SETS = ("alex_bimanual_hold", "alex_hand_over")
"""The scenarios of the ``scenarios`` sets (a missing one is skipped, with a note)."""


@dataclass(frozen=True)
class BenchConfig:
    """Sizes of one benchmark run.

    Attributes:
        name: Label written in the report (``"quick"``, ``"full"``, ...).
        random_cases: ``(n, steps, warmup)`` per random stream: variables, ticks, and the
            first ticks left out of the time statistics (warm-start build-up).
        duration_s: Simulated time of the capture run and of every closed-loop run (s);
            ``None``: the scenario's duration.
        capture_window: Consecutive ticks captured per window (warm starts stay meaningful).
        capture_period: A window starts every this many ticks (from tick 0).
        closed_loop_solvers: Solvers run in closed loop (names of :mod:`wbqp.bench.solvers`).
        top_weight: Weight of the first level of the weighted QP.
        weight_ratio: Ratio of the weights of two consecutive levels of the weighted QP.
        seed: Seed of the random streams.
        scenario: The scenario of the real and closed-loop sets.
        ik_ticks: Ticks of the ``ik`` set's capture run and of each of its closed loops.
        ik_loop_solvers: Solvers run in closed loop on the ``ik`` problem (``pink``: when
            installed).
        scenario_sets: Scenarios (bundled names or paths) of the ``scenarios`` sets: levels
            captured from an HQP run, and the stage-1 tick of HQP and of the projection law
            (:mod:`wbqp.bench.scenario_set`).
        scenario_durations: ``(name, seconds)``: the simulated time of a scenario set's runs
            when it is not the scenario's duration.
        scenario_duration_s: Cap on the simulated time of every scenario set (s); ``None``:
            none.
        scenario_window: Consecutive ticks captured per window of a scenario set.
        scenario_period: A window starts every this many ticks (and after every event of
            the phase script).
        cold_start_runs: Fresh processes timed per command of the ``cold-start`` set.
        bullet_period: Stage-1 period of the ``bullet`` run (s; the paper's 2 ms).
        bullet_substeps: Physics steps per stage-1 tick of the ``bullet`` run.
        bullet_duration_s: Simulated time of the ``bullet`` run (s); ``None``: the
            scenario's.
    """

    name: str
    random_cases: tuple[tuple[int, int, int], ...]
    duration_s: float | None
    capture_window: int
    capture_period: int
    closed_loop_solvers: tuple[str, ...]
    top_weight: float = 1e4
    weight_ratio: float = 1e2
    seed: int = 0
    scenario: str = "object_exchange"
    ik_ticks: int = 3000
    ik_loop_solvers: tuple[str, ...] = (
        "hqp-proxqp-warm",
        "hqp-proxqp-pure",
        "daqp-native",
        "weighted-proxqp",
        "weighted-daqp",
        "pink",
    )
    scenario_sets: tuple[str, ...] = SCENARIO_SETS
    scenario_durations: tuple[tuple[str, float], ...] = ()
    scenario_duration_s: float | None = None
    scenario_window: int = 10
    scenario_period: int = 50
    cold_start_runs: int = 5
    bullet_period: float = 0.002
    bullet_substeps: int = 1
    bullet_duration_s: float | None = None


FULL = BenchConfig(
    name="full",
    random_cases=((22, 400, 20), (90, 150, 10)),
    duration_s=None,
    capture_window=10,
    capture_period=50,
    closed_loop_solvers=(
        "hqp-proxqp-warm",
        "hqp-proxqp-cold",
        "hqp-daqp",
        "daqp-native",
        "projection",
        "weighted-proxqp",
        "weighted-daqp",
    ),
)
"""The committed report's configuration (several minutes on two cores)."""

QUICK = BenchConfig(
    name="quick",
    random_cases=((22, 60, 10), (90, 30, 5)),
    duration_s=None,
    capture_window=5,
    capture_period=50,
    closed_loop_solvers=("hqp-proxqp-warm", "daqp-native", "projection", "weighted-daqp"),
    ik_ticks=400,
    scenario_duration_s=0.3,
    scenario_window=3,
    scenario_period=25,
    cold_start_runs=3,
    bullet_duration_s=1.0,
)
"""``wbqp bench --quick``: every set, fewer ticks (under three minutes on two cores); the
scenario sets cover the first 0.3 s of each scenario only."""

TINY = BenchConfig(
    name="tiny",
    random_cases=((10, 6, 1),),
    duration_s=0.03,
    capture_window=3,
    capture_period=5,
    closed_loop_solvers=("hqp-proxqp-warm", "projection", "weighted-daqp"),
    ik_ticks=5,
    ik_loop_solvers=("hqp-proxqp-warm", "pink"),
    scenario_sets=(),
    scenario_duration_s=0.01,
    scenario_window=2,
    scenario_period=3,
    cold_start_runs=1,
    bullet_duration_s=0.02,
)
"""A smoke configuration for the tests (seconds; no scenario set: ``tests/bench`` adds one)."""
