"""What the bench measures and how much: defaults, the ``--quick`` smoke settings, the engines."""
from __future__ import annotations

from dataclasses import dataclass

from adapters.registry import EngineSpec, is_available, parse_engine_list, parse_spec

DEFAULT_NS = (10, 25, 50, 100, 200)
QUICK_NS = (10, 50)
DEFAULT_DTS = (8e-3, 4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4, 1.25e-4)
QUICK_DTS = (4e-3, 2e-3, 1e-3)
DRAKE_ACCURACIES = (1e-4, 1e-6, 1e-8, 1e-10)
QUICK_DRAKE_ACCURACIES = (1e-6, 1e-10)
#: measures in the order they run
MEASURES = ("mission", "scaling", "native", "accuracy")
#: kinds of scaling case: the generated assemblies of :mod:`harness.mission.generate` and URDF robots
GENERATED_KINDS = ("chain", "tree")
ROBOTS_KIND = "robots"
SCALING_KINDS = GENERATED_KINDS + (ROBOTS_KIND,)
DEFAULT_ROBOTS = ("ur5", "panda", "z1")
QUICK_ROBOTS = ("ur5",)
# Option variants measured by the full bench besides each engine's default (when installed).
VARIANTS = ("rw:kernel=numpy", "mujoco:integrator=euler", "drake:plant=discrete")

PIN = "pinocchio"


@dataclass
class BenchSettings:
    quick: bool = False
    ns: tuple = DEFAULT_NS
    kinds: tuple = SCALING_KINDS
    robots: tuple = DEFAULT_ROBOTS
    dts: tuple = DEFAULT_DTS
    drake_accuracies: tuple = DRAKE_ACCURACIES
    repeats: int = 3
    scaling_dt: float = 1e-3
    scaling_horizon: float = 0.3  # s of the 1 s motion (ramp-up and cruise)
    scaling_output_rate_hz: float = 100.0
    native_warmup_steps: int = 10  # steps through the adapter's advance before the native calls are timed
    native_steps: int = 100  # native_step calls per repeat (fewer when the case has fewer steps)
    native_repeats: int = 5
    accuracy_duration: float = 1.0
    accuracy_accel: float = 0.2
    accuracy_output_rate_hz: float = 25.0  # every 40 ms: a multiple of every swept step, so all runs share the rows
    mission_stage_duration: float | None = None  # None: the paper mission as written
    mission_stage_accel: float | None = None
    budget_s: float = 120.0  # per timed run: longer runs stop (and take no further repeats)
    measures: tuple = MEASURES
    scenario: str = ""

    @classmethod
    def make(cls, quick: bool, **over) -> "BenchSettings":
        s = cls()
        if quick:
            s = cls(quick=True, ns=QUICK_NS, robots=QUICK_ROBOTS, dts=QUICK_DTS, drake_accuracies=QUICK_DRAKE_ACCURACIES,
                    repeats=1, scaling_horizon=0.05, native_warmup_steps=5, native_steps=15, native_repeats=3,
                    accuracy_duration=0.2, accuracy_accel=0.04, mission_stage_duration=0.25, mission_stage_accel=0.05,
                    budget_s=20.0)
        for k, v in over.items():
            if v is not None:
                setattr(s, k, v)
        return s


def engine_specs(spec: str | None, quick: bool) -> tuple[list[EngineSpec], list[str]]:
    """The engines to measure (reference always first); ``all``/None adds the option variants
    (full bench only)."""
    specs, notes = parse_engine_list(spec or "all", with_reference=True)
    if (spec is None or spec == "all") and not quick:
        for v in VARIANTS:
            s = parse_spec(v)
            if is_available(s.name):
                specs.append(s)
    return specs, notes
