"""FeedbackLaw: the per-period law shared by the offline loop and the feedback_controller node."""
import math

import numpy as np
import pytest

from crane_sc.core.control import ControllerConfigError, ControllerInputError, FeedbackLaw, LQRController
from crane_sc.core.feedforward import FeedforwardSample
from crane_sc.core.params import CraneParams, Limits

P, L, DT = CraneParams(), Limits(), 0.01


def sample(y=(10.0, 5.0, 0.0), v=(0.0, 0.0, 0.0), u=(0.0, 0.0)):
    return FeedforwardSample(0, u, y, v, (0.0, 0.0, 0.0), 126.5, 1, 0.0)


def test_sc_mode_passes_the_feedforward_through_the_limiter():
    law = FeedbackLaw("sc", P, L, DT)
    assert law.command((10, 5, 0), (0, 0, 0), sample(u=(0.01, -0.02))) == (0.01, -0.02)
    law.reset()
    u = law.command((10, 5, 0), (0, 0, 0), sample(u=(5.0, 0.0)))  # rate limit: 3 m/s^2 x 10 ms
    assert u[0] == pytest.approx(0.03) and law.saturated
    with pytest.raises(ControllerInputError):
        law.command((10, 5, 0), (0, 0, 0), sample(u=(math.nan, 0.0)))


@pytest.mark.parametrize("l", [3.0, 5.0, 7.3, 12.0])
def test_lqr_gain_table_matches_a_direct_linearisation(l):
    law = FeedbackLaw("lqr", P, L, DT)
    law.set_operating_point(l)
    K = np.array(law.gain)
    ref = LQRController(P, L, DT, l_f=l).K
    assert np.allclose(K, ref, rtol=2e-2)  # grid step 0.1 m: nearest gridded rope length
    law.set_operating_point(float(np.round(l, 1)))
    assert np.allclose(np.array(law.gain), LQRController(P, L, DT, l_f=float(np.round(l, 1))).K, rtol=1e-9)


def test_scheduled_lqr_follows_the_desired_rope_length():
    law = FeedbackLaw("lqr", P, L, DT, schedule=True)
    law.command((10, 4.0, 0), (0, 0, 0), sample(y=(10, 4.0, 0)))
    g4 = law.gain
    law.command((10, 9.0, 0), (0, 0, 0), sample(y=(10, 9.0, 0)))
    assert law.gain != g4
    assert np.allclose(np.array(law.gain), LQRController(P, L, DT, l_f=9.0).K, rtol=1e-9)


def test_feedback_acts_against_an_error_and_bad_modes_are_refused():
    for mode in ("lqr", "smc"):
        law = FeedbackLaw(mode, P, L, DT, rate_limit=False)
        u = law.command((10.2, 5.0, 0.0), (0, 0, 0), sample())  # trolley 0.2 m ahead of the desired state
        assert u[0] < 0.0, mode
    with pytest.raises(ControllerConfigError):
        FeedbackLaw("pid", P, L, DT)


def test_travel_guard_stops_the_trolley_before_the_rail_end():
    """A feedforward that keeps asking for 1 m/s towards the rail end: the commanded trolley decelerates in time
    and the simulated trolley (drive lag, rate limits) stops inside the rail, short of the end stop."""
    from crane_sim.plant import CranePlant, PlantConfig

    lim = L.with_(s=(0.0, 13.0))
    plant = CranePlant(PlantConfig.for_crane(P, lim, DT, sensors=None))
    plant.reset((11.0, 5.0, 0.0))
    law = FeedbackLaw("sc", P, lim, DT)
    s_max = 0.0
    for _ in range(800):
        _, y, v = plant.true_state
        u = law.command(y, v, sample(y=y, u=(1.0, 0.0)))
        assert abs(u[0]) <= 3.0
        plant.step(u)
        s_max = max(s_max, plant.true_state[1][0])
    _, y, v = plant.true_state
    assert 12.9 < y[0] < 13.0 - 0.04 + 1e-3 and abs(v[0]) < 1e-3 and s_max < 13.0  # stopped at the margin
    # commanding away from the end is still allowed
    assert law.command(y, v, sample(y=y, u=(-0.5, 0.0)))[0] < 0.0


def test_travel_guard_bounds_and_bad_positions():
    law = FeedbackLaw("sc", P, L, DT)
    law.limiter.set_position(20.0, 5.0)  # at the rail end: nothing further
    assert law.limiter.travel_bounds(0)[1] == 0.0 and law.limiter.travel_bounds(0)[0] < -1.0
    with pytest.raises(ControllerInputError):
        law.limiter.set_position(math.nan, 5.0)
