import numpy as np
import pytest

from conftest import shortened_mission_text
from harness.model.motion import Trapezoid
from harness.mission.plan import compile_mission
from harness.sim.grid import samples as sample_times
from harness.sim.grid import step_ends as time_grid
from harness.sim.runner import run_engine


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    p = tmp_path_factory.mktemp("tiny") / "tiny.toml"
    p.write_text(shortened_mission_text(1.0, 0.25))
    return compile_mission(p)


@pytest.fixture(scope="module")
def reference_run(tiny):
    run = run_engine(tiny, "reference")
    assert run.status == "ok", run.message
    return run


def test_trapezoid_profile_reaches_target_with_breakpoints():
    p = Trapezoid(2.0, 10.0, 0.5, np.radians(120))
    assert p.breakpoints == (2.0, 2.5, 11.5, 12.0)
    assert p.evaluate(12.0)[0] == pytest.approx(np.radians(120), rel=1e-15)
    assert p.evaluate(2.0)[:2] == (0.0, 0.0)
    # left and right accelerations at the end of the ramp
    assert p.evaluate(2.5, piece_time=2.4999)[2] == pytest.approx(p.accel)
    assert p.evaluate(2.5, piece_time=2.5001)[2] == 0.0
    # continuity of q and qd across breakpoints
    for b in p.breakpoints[1:3]:
        l, r = p.evaluate(b, piece_time=b - 1e-6), p.evaluate(b, piece_time=b + 1e-6)
        assert l[0] == pytest.approx(r[0], abs=1e-15) and l[1] == pytest.approx(r[1], abs=1e-15)


def test_time_grid_hits_breakpoints_and_output_times_from_indices():
    bps = (0.0, 0.5, 9.5, 10.0)
    g = time_grid(0.0, 10.0, 1e-3, 0.01, bps, adaptive=False)
    assert len(g) == 10000
    assert g[-1] == 10.0 and 0.5 in g and 9.5 in g
    assert np.all(np.diff(g) > 0) and np.max(np.diff(g)) <= 1e-3 + 1e-12  # float spacing of i * dt
    g8 = time_grid(0.0, 10.0, 8e-3, 0.01, bps, adaptive=False)
    assert 0.5 in g8 and np.max(np.diff(g8)) <= 8e-3 + 1e-12
    s = sample_times(0.0, 10.0, 0.01, bps)
    assert s[0.0] == ["right"] and s[10.0] == ["left"] and s[0.5] == ["left", "right"]
    assert len(s) == 1001


def test_reference_run_samples_and_conserves_momentum(tiny, reference_run):
    df = reference_run.frame()
    assert set(df["stage"]) == {1, 2, 3}
    # 100 Hz grid plus left/right rows at interior breakpoints (2 per stage)
    for s in (1, 2, 3):
        part = df[df["stage"] == s]
        assert len(part) == 101 + 2
        assert sorted(part[part["side"] == "left"]["t"].round(9).tolist())[:1] == [round(tiny.stages[s - 1].start + 0.25, 9)]
    assert df["linear_momentum_drift_rel"].max() < 1e-12
    assert df["angular_momentum_drift_rel"].max() < 1e-12
    assert df["com_drift_m"].max() < 1e-12
    # joints follow the prescribed profile: module angles at stage ends are the stage targets
    end1 = df[(df["stage"] == 1)].iloc[-1]
    assert end1["q_m3_deg"] == pytest.approx(240.0, abs=1e-9) and end1["q_m6_deg"] == pytest.approx(-120.0, abs=1e-9)
    end3 = df[(df["stage"] == 3)].iloc[-1]
    assert end3["q_m3_deg"] == pytest.approx(0.0, abs=1e-9) and end3["q_m10_deg"] == pytest.approx(120.0, abs=1e-9)
    # module 10 has no torque while stowed, and one once it is the arm's end
    assert df[df["stage"] < 3]["tau_m10"].isna().all() and df[df["stage"] == 3]["tau_m10"].notna().all()
    # the torque jumps at the end of an acceleration phase: left and right rows differ there
    bp = df[(df["stage"] == 1) & (df["t"].round(9) == 0.25)]
    assert len(bp) == 2 and abs(bp["tau_m3"].iloc[0] - bp["tau_m3"].iloc[1]) > 1e-3
    # events: momentum through the transfer, recorded per event
    assert [e["stage"] for e in reference_run.events] == [2, 3]
    for e in reference_run.events:
        assert np.allclose(e["linear_momentum_after"], e["linear_momentum_before"], atol=1e-12)


def test_reference_is_converged_in_its_tolerance(tiny, reference_run):
    loose = run_engine(tiny, "reference:rtol=1e-10,atol=1e-12")
    a = reference_run.frame()
    b = loose.frame()
    from harness.model.metrics import orientation_difference_deg

    d = orientation_difference_deg(a[["base_qw", "base_qx", "base_qy", "base_qz"]].to_numpy(),
                                   b[["base_qw", "base_qx", "base_qy", "base_qz"]].to_numpy())
    assert d.max() < 1e-8
    assert a["base_attitude_deg"].max() > 0.1  # the motion really turns the base


def test_engine_failure_is_a_status_row(tiny):
    run = run_engine(tiny, "no-such-engine")
    assert run.status == "failed" and "unknown engine" in run.message


@pytest.mark.parametrize("engine", ["nan=fake_engines:NaNEngine", "block-nan=fake_engines:BlockNaNEngine"])
@pytest.mark.parametrize("at", [0.0005, 0.237, 0.9995])
def test_divergence_is_caught_at_its_first_sample_and_the_record_ends_before_it(tiny, at, engine):
    """Samples are checked in blocks (of the check, or of an engine's record_block calls): the message
    names the first non-finite sample wherever it falls in a block, and the time series stops just
    before it."""
    from adapters.registry import parse_spec

    run = run_engine(tiny, parse_spec(f"{engine}:at={at}"))
    first = np.ceil(at * 100 - 1e-9) / 100  # the first 100 Hz sample at or after ``at``
    assert run.status == "diverged"
    assert run.message == f"non-finite body state at t = {first:.4f} s (stage 1)"
    t = np.asarray(run.columns["t"])
    assert len(t) and t.max() < first - 1e-12
    assert np.isfinite(np.asarray(run.columns["base_wx_deg_s"], dtype=float)).all()


@pytest.mark.parametrize("name", ["rw", "reference"])
def test_block_recording_engine_gives_the_per_sample_loop_s_records(tiny, name):
    """The R-W engine and the reference record blocks of samples in one call each; the run loop's
    per-sample calls (advance, body_states, state, joint_torques) on the same engine give the same time
    series, bit for bit, through the docking events."""
    from adapters.registry import parse_spec

    cls = parse_spec(name).engine_class()

    class PerSample(cls):
        def records_blocks(self, motion):
            return False

    class Counting(cls):
        blocks = 0

        def record_block(self, t0, block, motion):
            type(self).blocks += 1
            super().record_block(t0, block, motion)

    blocks, samples = run_engine(tiny, Counting(dt=tiny.dt)), run_engine(tiny, PerSample(dt=tiny.dt))
    assert Counting.blocks == len(tiny.stages)  # stages of 101 samples: one block each
    assert blocks.status == samples.status == "ok" and blocks.steps == samples.steps > 0
    assert len(blocks.events) == len(samples.events) == 2
    assert list(blocks.columns) == list(samples.columns)
    for col, a in blocks.columns.items():
        b = samples.columns[col]
        if a.dtype == object:
            assert list(a) == list(b), col
        else:
            np.testing.assert_array_equal(a, b, err_msg=col)
    for pa, pb in zip(blocks.poses, samples.poses):
        np.testing.assert_array_equal(pa["quat"], pb["quat"])


def test_budget_stops_a_block_recording_engine_after_a_block(tiny):
    """Stages of 101 samples are one block each: the run stops at the first stage's end."""
    from harness.sim.runner import BLOCK_SAMPLES

    assert BLOCK_SAMPLES > 101
    run = run_engine(tiny, "rw", budget_s=1e-9)
    assert run.status == "ok" and not run.completed
    assert run.message == f"stopped at t = {tiny.stages[1].start:.3f} s of {tiny.duration:g} s: over the 1e-09 s budget"
    assert set(run.columns["stage"]) == {1} and len(run.columns["t"]) > 101


def test_prepared_grids_travel_with_the_plan_and_are_not_built_again(tiny, monkeypatch):
    """prepare_grids makes each stage's grids once; a pickled plan (what an isolated engine receives)
    carries them, and the run loop takes them instead of building its own."""
    import pickle

    import harness.sim.grid as grid

    plan = pickle.loads(pickle.dumps(tiny))
    grid.prepare_grids(plan, [plan.dt, plan.dt / 2])
    assert all(len(st.grids) == 4 for st in plan.stages)  # two steps, fixed and adaptive
    copy = pickle.loads(pickle.dumps(plan))

    def refuse(*args, **kwargs):
        raise AssertionError("grid built again")

    monkeypatch.setattr(grid, "build_grid", refuse)
    for engine in ("rw", "reference"):
        run = run_engine(copy, engine)
        assert run.status == "ok", run.message
    assert run_engine(copy, "rw", dt=plan.dt / 2).status == "ok"
    assert run_engine(copy, "rw", dt=plan.dt / 4).status == "failed"  # not prepared: built, refused here
