from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PAPER = ROOT / "scenarios" / "paper_mission.toml"


def shortened_mission_text(duration: float = 2.0, accel: float = 0.5) -> str:
    """The paper mission with shorter stages (same events and angles), for fast tests: its parsed
    TOML rewritten (harness.mission.variants), as sweeps and the bench do."""
    from harness.mission.variants import apply_params, dumps_toml, read_toml

    data, _ = apply_params(read_toml(PAPER), {"stages.duration": duration, "stages.accel_time": accel}, PAPER)
    return dumps_toml(data)


@pytest.fixture(scope="session")
def paper_path() -> Path:
    return PAPER


@pytest.fixture(scope="session")
def short_mission(tmp_path_factory) -> Path:
    p = tmp_path_factory.mktemp("scenarios") / "short_mission.toml"
    p.write_text(shortened_mission_text())
    return p


@pytest.fixture(scope="session")
def paper():
    from harness.mission.plan import load_scenario

    return load_scenario(PAPER)


@pytest.fixture(scope="session")
def scenario(paper):
    """The paper mission scenario (alias used by the adapter tests)."""
    return paper


@pytest.fixture(scope="session")
def trees(paper):
    """The three paper stage trees (after each stage's events)."""
    from harness.mission.plan import stage_trees

    return stage_trees(paper)


# --- a short stage-1 motion and its reference solution (MuJoCo and Drake adapter tests) ------------
SAMPLES = (0.1, 0.25, 0.5, 0.75, 1.0)  # includes the breakpoints 0.25 and 0.75


@pytest.fixture(scope="module")
def stage1(scenario):
    """Stage-1 tree and state at rest, and its motion shortened to 1 s with 0.25 s ramps."""
    from harness.mission.plan import initial_tree, stage_motion_profiles
    from harness.model.motion import JointMotion, Trapezoid

    tree, state = initial_tree(scenario)
    full = stage_motion_profiles(scenario, 0, tree, 0.0)
    profiles = {k: Trapezoid(0.0, 1.0, 0.25, p.delta) for k, p in full.profiles.items()}
    return tree, state, JointMotion(full.joint_names, full.q0, profiles)


@pytest.fixture(scope="module")
def reference(stage1):
    from adapters.reference import ReferenceEngine

    tree, state, motion = stage1
    ref = ReferenceEngine(rtol=1e-12, atol=1e-14)
    ref.load(tree, state, 0.0)
    out, t0 = {}, 0.0
    for t1 in SAMPLES:
        ref.step(t0, t1, motion)
        out[t1] = ref.state()
        t0 = t1
    return out


# --- shared by the adapter tests -------------------------------------------------------------------
def random_state(tree, seed, base_position=None):
    """A random state (w >= 0 quaternion, as adapters report it), optionally at a given base position."""
    import numpy as np

    from harness.model.tree import TreeState

    rng = np.random.default_rng(seed)
    qt = rng.normal(size=4)
    qt *= np.sign(qt[0])  # adapters report the quaternion with w >= 0
    return TreeState(
        np.asarray(base_position if base_position is not None else rng.normal(size=3), float),
        qt / np.linalg.norm(qt),
        rng.normal(size=3),
        rng.normal(size=3),
        rng.uniform(-np.pi, np.pi, tree.n_joints),
        rng.normal(size=tree.n_joints),
    )


def assert_state_round_trip_and_body_frames(engine, tree, state) -> None:
    """load -> state() is exact, and the engine's body states equal the canonical kinematics."""
    import numpy as np

    from harness.model import kinematics as K

    engine.load(tree, state, 0.0)
    back = engine.state()
    for a, b in zip(back.__dict__.values(), state.__dict__.values()):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-13)
    mine, ref = engine.body_states(), K.body_states(tree, state)
    for name in ("R", "origin", "com", "v", "w"):
        np.testing.assert_allclose(getattr(mine, name), getattr(ref, name), rtol=0, atol=1e-12, err_msg=name)
