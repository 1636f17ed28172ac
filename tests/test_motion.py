"""Prescribed motions: trapezoid pieces and the choice of a piece on either side of an instant."""
import numpy as np
import pytest

from harness.model.motion import JointMotion, Trapezoid


@pytest.fixture
def motion():
    # two timings: breakpoints 0, 0.25, 0.75, 1 and 0, 0.5, 1.5, 2 (stage 0 .. 2 s)
    a = Trapezoid(0.0, 1.0, 0.25, 1.0)
    b = Trapezoid(0.0, 2.0, 0.5, -2.0)
    return JointMotion(("m1", "m2"), np.zeros(2), {"m1": a, "m2": b}, 0.0, 2.0)


def test_side_time_selects_the_pieces_meeting_at_a_breakpoint(motion):
    left, right = motion.side_time(0.25, "left"), motion.side_time(0.25, "right")
    assert left == pytest.approx(0.125) and right == pytest.approx(0.375)
    qdd_left = motion.evaluate(0.25, piece_time=left)[2]
    qdd_right = motion.evaluate(0.25, piece_time=right)[2]
    assert qdd_left[0] > 0 and qdd_right[0] == 0.0  # accelerating before, cruising after
    assert qdd_left[1] == qdd_right[1]  # m2's ramp continues through m1's breakpoint


def test_side_time_away_from_breakpoints_is_in_the_same_piece(motion):
    for t in (0.1, 0.6, 1.2, 1.9):
        pieces = {motion.piece(motion.side_time(t, s)) for s in ("left", "right")}
        assert pieces == {motion.piece(t)}


def test_side_time_at_the_stage_bounds_and_round_off(motion):
    assert motion.piece(motion.side_time(0.0, "right")) == motion.piece(0.01)
    assert motion.piece(motion.side_time(2.0, "left")) == motion.piece(1.99)
    # an instant a round-off away from a breakpoint counts as the breakpoint
    assert motion.side_time(0.25 + 1e-14, "left") == pytest.approx(0.125)
    assert motion.side_time(0.25 - 1e-14, "right") == pytest.approx(0.375)


def test_side_time_rejects_an_unknown_side(motion):
    with pytest.raises(ValueError, match="side"):
        motion.side_time(0.25, "middle")


# --- piecewise polynomial profiles -----------------------------------------------------------------
import math  # noqa: E402

from scipy.integrate import solve_ivp  # noqa: E402

from harness.model.motion import CubicSplineProfile, Profile, QuinticSegments  # noqa: E402


def left_right(profile, t, eps=1e-6):
    """(q, qd, qdd) at t on the pieces just before and just after t."""
    return np.array(profile.evaluate(t, t - eps)), np.array(profile.evaluate(t, t + eps))


@pytest.fixture
def quintic():
    rng = np.random.default_rng(7)
    knots = np.cumsum(rng.uniform(0.2, 1.5, 6)) + 3.0  # absolute times, not starting at 0
    p, v, a = rng.normal(size=6), rng.normal(size=6), rng.normal(size=6)
    return QuinticSegments(knots, p, v, a)


def test_quintic_takes_the_given_values_at_every_knot_on_both_sides(quintic):
    q = quintic
    for k, t in enumerate(q.knots):
        given = np.array([q.positions[k] - q.positions[0], q.velocities[k], q.accelerations[k]])
        left, right = left_right(q, t)
        if k > 0:
            np.testing.assert_allclose(left, given, rtol=0, atol=1e-12)
        if k < len(q.knots) - 1:
            np.testing.assert_allclose(right, given, rtol=0, atol=1e-12)
            assert right[0] == given[0]  # the value at a left knot is stored, not computed
    start = q.evaluate(q.knots[0])
    assert start[0] == 0.0  # the displacement from the start value
    np.testing.assert_allclose(start[1:], [q.velocities[0], q.accelerations[0]], rtol=0, atol=1e-12)
    assert q.value_at_start == q.positions[0]


def test_quintic_is_c2_and_its_third_derivative_jumps_at_interior_knots(quintic):
    q = quintic
    for t in q.knots[1:-1]:
        left, right = left_right(q, t)
        np.testing.assert_allclose(left, right, rtol=0, atol=1e-12)
        # third derivative from the stored coefficients (6 c3): different on the two sides
        k = q.piece(t)
        h = t - q.knots[k - 2]
        c_left, c_right = q.coefficients[k - 2], q.coefficients[k - 1]
        jerk_left = 6 * c_left[3] + 24 * c_left[4] * h + 60 * c_left[5] * h * h
        assert abs(jerk_left - 6 * c_right[3]) > 1e-3
    assert q.breakpoints == q.knots


def test_quintic_outside_its_knots_holds_its_end_values(quintic):
    q = quintic
    assert q.evaluate(q.knots[0] - 1.0) == (0.0, 0.0, 0.0)
    end = q.evaluate(q.knots[-1] + 1.0)
    assert end == (q.positions[-1] - q.positions[0], 0.0, 0.0)
    assert q.piece(q.knots[0] - 1.0) == 0 and q.piece(q.knots[-1]) == len(q.knots)


def test_quintic_is_fifth_degree_and_reproduces_a_quintic_polynomial():
    c = np.array([0.0, 0.3, -0.2, 0.05, 0.01, -0.002])  # q(t) = sum c_j t^j
    poly = np.polynomial.Polynomial(c)
    knots = np.array([0.0, 0.7, 2.0, 3.1])
    qs = QuinticSegments(knots, poly(knots), poly.deriv(1)(knots), poly.deriv(2)(knots))
    for t in np.linspace(0, 3.1, 57):
        np.testing.assert_allclose(qs.evaluate(t, min(t, 3.0)), [poly(t), poly.deriv(1)(t), poly.deriv(2)(t)], rtol=0, atol=1e-12)


def test_quintic_rejects_bad_knots_and_lengths():
    with pytest.raises(ValueError, match="increasing"):
        QuinticSegments([0.0, 1.0, 1.0], [0, 1, 2])
    with pytest.raises(ValueError, match="same length"):
        QuinticSegments([0.0, 1.0], [0, 1], [0.0])


@pytest.fixture
def spline():
    t = np.array([1.0, 1.3, 1.9, 2.2, 3.0, 3.4])
    return CubicSplineProfile(t, 0.5 + np.sin(2 * t) + 0.1 * t)


def five_point_derivatives(profile, t, piece_time, h=1e-3):
    """First and second derivative by the five-point central differences (exact for a cubic), all
    stencil points on the polynomial of ``piece_time``."""
    f = [profile.evaluate(t + k * h, piece_time)[0] for k in (-2, -1, 0, 1, 2)]
    d1 = (f[0] - 8 * f[1] + 8 * f[3] - f[4]) / (12 * h)
    d2 = (-f[0] + 16 * f[1] - 30 * f[2] + 16 * f[3] - f[4]) / (12 * h * h)
    return d1, d2


def test_spline_derivatives_are_exact(spline):
    s = spline
    h = 1e-3
    for a, b in zip(s.knots[:-1], s.knots[1:]):
        for t in np.linspace(a + 2 * h, b - 2 * h, 7):  # the stencil inside the interval
            q, qd, qdd = s.evaluate(t, 0.5 * (a + b))
            d1, d2 = five_point_derivatives(s, t, 0.5 * (a + b))
            assert abs(qd - d1) < 1e-10 and abs(qdd - d2) < 1e-7
            # scipy's own derivatives of the same spline (which picks the interval of t itself)
            np.testing.assert_allclose([q, qd, qdd], [s.spline(t), s.spline(t, 1), s.spline(t, 2)], rtol=0, atol=1e-12)


def test_spline_interpolates_and_meets_its_boundary_conditions():
    t = np.array([0.0, 0.4, 1.0, 1.5, 2.5])
    y = np.array([0.2, 0.5, -0.1, 0.3, 0.9])
    for boundary in ("clamped", "natural", "not-a-knot"):
        s = CubicSplineProfile(t, y, boundary)
        for k, tk in enumerate(t[:-1]):
            assert s.evaluate(tk, tk + 1e-6)[0] == y[k] - y[0]
        assert s.evaluate(t[-1], t[-1] - 1e-6)[0] == pytest.approx(y[-1] - y[0], abs=1e-14)
        start, end = s.evaluate(t[0], t[0] + 1e-6), s.evaluate(t[-1], t[-1] - 1e-6)
        if boundary == "clamped":
            assert abs(start[1]) < 1e-14 and abs(end[1]) < 1e-14
        if boundary == "natural":
            assert abs(start[2]) < 1e-14 and abs(end[2]) < 1e-14
        for tk in t[1:-1]:  # C2 at the interior knots
            left, right = left_right(s, tk)
            np.testing.assert_allclose(left, right, rtol=0, atol=1e-12)
    with pytest.raises(ValueError, match="boundary"):
        CubicSplineProfile(t, y, "periodic")


def test_spline_breakpoints_are_its_ends_but_pieces_are_its_intervals(spline):
    s = spline
    assert s.breakpoints == (1.0, 3.4)
    assert [s.piece(t) for t in (0.5, 1.0, 1.5, 2.0, 2.21, 3.39, 3.4)] == [0, 1, 2, 3, 4, 5, 6]


def test_spline_piece_time_chooses_the_side_of_a_knot_and_never_extrapolates(spline):
    s = spline
    t = 1.9  # an interior knot
    left = s.evaluate(t, 1.8)
    assert s.evaluate(t, 1.8) == left and s.evaluate(t + 1e-12, 1.8) == s.evaluate(t + 1e-12, 1.85)
    # a piece_time several intervals away (what side_time gives from the spline's two breakpoints)
    # leaves the polynomial of t itself
    for t in (1.1, 1.5, 2.0, 2.9, 3.3):
        assert s.evaluate(t, 1.0 + 1e-3) == s.evaluate(t)
        assert s.evaluate(t, 3.4 - 1e-3) == s.evaluate(t)
    # the polynomial of the interval containing piece_time, evaluated slightly past that interval's end
    # (an RK4 stage a round-off beyond a knot) is not another interval's
    inside = s.evaluate(1.9 + 1e-10, 1.6)
    assert inside == s.evaluate(1.9 + 1e-10, 1.89)


def test_trapezoid_sampled_by_a_spline_converges_in_q_at_second_order(paper):
    """A stage-1 trapezoid (m3: 240 deg in 10 s, 0.5 s ramps) sampled at 100 .. 800 Hz and
    interpolated by a clamped spline.  The trapezoid's acceleration jumps at 0, 0.5, 9.5 and 10 s:
    near those the spline's q error falls as h^2 (observed order 2.00), its q' error as h (1.00),
    and its q'' error does not fall at all (it stays about half the jump, 0.44 rad/s^2 of 0.88).
    More than 0.1 s away from them the spline matches the trapezoid to round-off (1e-12 rad)."""
    stage = paper.stages[0]
    tr = Trapezoid(0.0, stage.duration, stage.accel_time, math.radians(stage.motion_deg[3]))
    tt = np.linspace(0.0, stage.duration, 20001)
    exact = np.array([tr.evaluate(t) for t in tt])
    bps = np.array(tr.breakpoints)
    away = np.min(np.abs(tt[:, None] - bps[None, :]), axis=1) > 0.1
    errors = []
    for rate in (100, 200, 400, 800):
        ts = np.arange(int(stage.duration * rate) + 1) / rate
        s = CubicSplineProfile(ts, [tr.evaluate(t)[0] for t in ts])
        err = np.abs(np.array([s.evaluate(t) for t in tt]) - exact)
        errors.append(err.max(axis=0))
        assert err[away, 0].max() < 1e-10
    errors = np.array(errors)
    orders = np.log2(errors[:-1] / errors[1:])
    assert np.all(np.abs(orders[:, 0] - 2.0) < 0.05)
    assert np.all(np.abs(orders[:, 1] - 1.0) < 0.05)
    assert np.all(errors[:, 2] > 0.4 * tr.accel)  # q'' does not converge near the jumps


# --- RK4 on a spline: the order lost at a knot -------------------------------------------------------
def _rk4_step(f, t0, h, y, pt):
    k1 = f(t0, y, pt)
    k2 = f(t0 + h / 2, y + h / 2 * k1, pt)
    k3 = f(t0 + h / 2, y + h / 2 * k2, pt)
    k4 = f(t0 + h, y + h * k3, pt)
    return y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


KNOTS = np.linspace(0.0, 2.0, 21)
SMOOTH = CubicSplineProfile(KNOTS, np.sin(2 * KNOTS) + 0.3 * KNOTS**2, "not-a-knot")


def velocity_form(t, y, pt):
    """Like the momentum map: the right-hand side uses q and q'."""
    q, qd, _ = SMOOTH.evaluate(t, pt)
    return np.array([qd * np.cos(y[0]) + 0.1 * q])


def acceleration_form(t, y, pt):
    """Like the base dynamics: the right-hand side uses q'' (and q'), state (angle, rate)."""
    q, qd, qdd = SMOOTH.evaluate(t, pt)
    return np.array([y[1], qdd * np.cos(y[0]) - 0.2 * qd * y[1]])


def _exact(f, y0, t0, t1):
    """DOP853 one knot interval at a time (where the right-hand side is smooth)."""
    cuts = [t0] + [k for k in KNOTS if t0 < k < t1] + [t1]
    y = np.asarray(y0, dtype=float)
    for a, b in zip(cuts[:-1], cuts[1:]):
        y = solve_ivp(lambda t, y: f(t, y, 0.5 * (a + b)), (a, b), y, method="DOP853", rtol=2.3e-14, atol=1e-16).y[:, -1]
    return y


@pytest.mark.parametrize("f, y0, order_with_knot", [(velocity_form, [0.3], 3), (acceleration_form, [0.3, 0.1], 2)])
def test_rk4_local_order_on_a_step_containing_a_spline_knot(f, y0, order_with_knot):
    for theta, expected in ((0.25, order_with_knot), (0.0, 5)):  # knot a quarter into the step / at its start
        errors = []
        for h in (0.04, 0.02, 0.01, 0.005):
            t0 = 1.0 - theta * h
            errors.append(np.abs(_rk4_step(f, t0, h, np.array(y0), t0 + h / 2) - _exact(f, y0, t0, t0 + h))[-1])
        orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
        assert np.all(np.abs(orders - expected) < 0.25), orders


def _rk4_global_error(f, y0, n):
    h, y = 2.0 / n, np.array(y0, dtype=float)
    for i in range(n):
        y = _rk4_step(f, i * h, h, y, (i + 0.5) * h)
    return np.abs(y - _exact(f, y0, 0.0, 2.0))[-1]


def test_rk4_global_order_four_with_knots_on_the_grid_and_two_without():
    on_grid = [_rk4_global_error(acceleration_form, [0.3, 0.1], 20 * 2**k) for k in range(4)]  # h divides 0.1
    off_grid = [_rk4_global_error(acceleration_form, [0.3, 0.1], 23 * 2**k) for k in range(1, 5)]
    assert np.all(np.abs(np.log2(np.array(on_grid[:-1]) / np.array(on_grid[1:])) - 4.0) < 0.15)
    assert np.all(np.abs(np.log2(np.array(off_grid[:-1]) / np.array(off_grid[1:])) - 2.0) < 0.15)
    assert _rk4_global_error(velocity_form, [0.3], 160) < 1e-8  # velocity form: below its h^3 bound


# --- JointMotion with mixed profiles ---------------------------------------------------------------
class Ramp:
    """A profile JointMotion knows nothing about: q = r (t - start)^2 / 2 on [start, end]."""

    def __init__(self, start, end, r):
        self.start, self.end, self.r = start, end, r

    @property
    def breakpoints(self):
        return (self.start, self.end)

    def piece(self, t):
        return bisect_right(self.breakpoints, t)

    def evaluate(self, t, piece_time=None):
        k = self.piece(t if piece_time is None else piece_time)
        if k == 0:
            return 0.0, 0.0, 0.0
        u = (t if k == 1 else self.end) - self.start
        return 0.5 * self.r * u * u, (self.r * u if k == 1 else 0.0), (self.r if k == 1 else 0.0)


from bisect import bisect_right  # noqa: E402


@pytest.fixture
def mixed():
    knots = np.linspace(0.0, 2.0, 41)
    profiles = {
        "m1": Trapezoid(0.0, 1.0, 0.25, 1.0),
        "m2": QuinticSegments([0.0, 0.6, 2.0], [0.3, 1.0, 0.5], [0.0, 1.0, 0.0], [0.0, -0.5, 0.0]),
        "m3": CubicSplineProfile(knots, np.sin(3 * knots)),
        "m4": CubicSplineProfile(knots, np.cos(knots)),  # shares m3's knots: one group
        "m6": Trapezoid(0.0, 2.0, 0.5, -2.0),
        "m7": Ramp(0.2, 1.7, 0.8),
        "m8": QuinticSegments([0.0, 1.1, 2.0], [0.0, 0.2, 0.0]),
    }
    q0 = np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8])
    return JointMotion(tuple(f"m{i}" for i in range(1, 9)), q0, profiles, 0.0, 2.0)


def test_mixed_evaluate_equals_per_profile_evaluation(mixed):
    rng = np.random.default_rng(3)
    times = list(rng.uniform(-0.2, 2.2, 200)) + list(mixed.knots)
    for t in times:
        for pt in (None, t - 1e-3, t + 1e-3, rng.uniform(0.0, 2.0)):
            q, qd, qdd = mixed.evaluate(t, pt)
            for i, name in enumerate(mixed.joint_names):
                p = mixed.profiles.get(name)
                want = np.array(p.evaluate(t, pt)) + [mixed.q0[i], 0, 0] if p else [mixed.q0[i], 0.0, 0.0]
                np.testing.assert_allclose([q[i], qd[i], qdd[i]], want, rtol=0, atol=1e-13, err_msg=f"{name} t={t} pt={pt}")
    assert all(isinstance(p, Profile) for p in mixed.profiles.values())


def test_mixed_breakpoints_and_knots(mixed):
    assert mixed.breakpoints == (0.0, 0.2, 0.25, 0.5, 0.6, 0.75, 1.0, 1.1, 1.5, 1.7, 2.0)
    spline_knots = set(mixed.profiles["m3"].knots)
    assert set(mixed.knots) == spline_knots | set(mixed.breakpoints)
    assert len(spline_knots - set(mixed.breakpoints)) > 30  # interior spline knots: knots, not breakpoints


def test_side_time_with_mixed_profiles(mixed):
    # at the quintic's knot 0.6 (a breakpoint): the two quintic pieces
    left, right = mixed.side_time(0.6, "left"), mixed.side_time(0.6, "right")
    assert left == pytest.approx(0.55) and right == pytest.approx(0.75 - 0.075)
    m2 = mixed.profiles["m2"]
    assert m2.piece(left) == 1 and m2.piece(right) == 2
    # at a spline knot that is not a breakpoint (0.65): both sides give the spline's value at the knot
    for side in ("left", "right"):
        q, qd, qdd = mixed.evaluate(0.65, mixed.side_time(0.65, side))
        np.testing.assert_allclose([q[2], qd[2], qdd[2]], np.array(mixed.profiles["m3"].evaluate(0.65)) + [0.3, 0, 0], atol=1e-12)
    # at the trapezoid breakpoint 0.25 the trapezoid's acceleration jumps, the quintic's does not
    qdd_left = mixed.evaluate(0.25, mixed.side_time(0.25, "left"))[2]
    qdd_right = mixed.evaluate(0.25, mixed.side_time(0.25, "right"))[2]
    assert qdd_left[0] > 0 and qdd_right[0] == 0.0
    assert qdd_left[1] == pytest.approx(qdd_right[1], abs=1e-12)
    # the smooth pieces: a spline's interior knots do not split them
    assert mixed.piece(0.61) == mixed.piece(0.69)
    assert mixed.piece(0.59) != mixed.piece(0.61)


def test_joint_motion_rejects_what_is_not_a_profile():
    with pytest.raises(TypeError, match="m1"):
        JointMotion(("m1",), np.zeros(1), {"m1": 0.5})
    with pytest.raises(ValueError, match="unknown joint"):
        JointMotion(("m1",), np.zeros(1), {"m2": Trapezoid(0.0, 1.0, 0.25, 1.0)})
