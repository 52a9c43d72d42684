import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mpjax import rollout as ro
from mpjax.dynamics import cannon
from tasks import registry


def launch(params, obs, t, key):
    return params


@pytest.mark.parametrize("alpha, speed, wind", [(0.6, 9.0, 0.5), (1.2, 5.0, 0.0), (0.2, 10.0, 1.0)])
def test_rollout_hits_closed_form_impact(alpha, speed, wind):
    task = registry.make("cannon", wind_low=wind, wind_high=wind, distance_low=4.0, distance_high=4.0)
    traj = ro.rollout(jax.random.PRNGKey(0), task, launch, jnp.array([alpha, speed]))
    x_impact = float(cannon.impact_distance(alpha, speed, wind, 1.0, 9.81))
    assert bool(traj.terminated)
    assert float(traj.final_state.x[0]) == pytest.approx(x_impact, abs=1e-3)
    assert float(traj.episode_return) == pytest.approx(-20 * (x_impact - 4.0) ** 2, rel=1e-3, abs=1e-3)
    expected_steps = int(np.ceil(float(cannon.flight_time(alpha, speed, 9.81)) / 0.01 - 1e-6))
    assert abs(int(traj.length) - expected_steps) <= 1


def test_ten_metres_reachable_without_wind():
    assert float(cannon.impact_distance(np.pi / 4, 10.0, 0.0, 1.0, 9.81)) == pytest.approx(100 / 9.81)
