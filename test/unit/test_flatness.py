"""The analytic flatness-based feedforward (reference of Fig. 2) really inverts Eq. 7."""
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from crane_sc.core import model
from crane_sc.core.flatness import flat_state
from crane_sc.core.params import CraneParams
from crane_sc.core.trajectory import paper_trajectory

P = CraneParams()


@pytest.mark.parametrize("name", ["paper1", "paper3"])
def test_u_flat_drives_eq7_along_the_path(name):
    traj = paper_trajectory(name)
    fs0 = flat_state(traj.sample(0.0), P)

    def rhs(t, x):
        u = flat_state(traj.sample(t), P).u
        return [x[3], x[4], x[5], *model.accelerations(x[:3], x[3:], u, P)]

    sol = solve_ivp(rhs, (0, traj.tf + 1), [*fs0.y, *fs0.v], method="DOP853", rtol=1e-12, atol=1e-12,
                    dense_output=True, max_step=0.02)
    err = max(np.hypot(*(np.array(model.output(sol.sol(t)[:3])) - traj.sample(t)[0]))
              for t in np.linspace(0, traj.tf + 1, 400))
    # the flat inputs keep the load on the desired path to about 1e-12 m: the integrator tolerance is 1e-12.
    assert err < 1e-9


def test_flat_state_at_rest_and_rope_force():
    fs = flat_state(paper_trajectory("paper1").sample(0.0), P)
    assert fs.y == pytest.approx((15.0, 4.0, 0.0)) and fs.u == pytest.approx((0.0, 0.0))
    assert fs.rope_force == pytest.approx(P.load_mass * P.g)
    # along the trajectory the flat rope force equals the model's rope force from (y, v, u)
    traj = paper_trajectory("paper3")
    for t in (1.0, 4.5, 7.0):
        fs = flat_state(traj.sample(t), P)
        assert model.rope_force(fs.y, fs.v, fs.u, P) == pytest.approx(fs.rope_force, rel=1e-9)
        assert model.output(fs.y) == pytest.approx(tuple(traj.sample(t)[0]), abs=1e-12)


def test_slack_rope_reference_is_refused():
    ref = np.zeros((5, 2))
    ref[0] = (10.0, 5.0)
    ref[2, 1] = 1.2 * P.g  # load pushed down faster than free fall
    with pytest.raises(ValueError, match="slack"):
        flat_state(ref, P)
