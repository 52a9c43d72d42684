"""Fuzz the public constructors and entry points of mpjax with bad input (issue 26, item 1).

Search methods (every registered one: Config, init, default_params, ask, tell), AICO's solve,
the GP's Config/make_params/condition/fit, LWR's make_params/fit, the rollout engine and DMPs
get wrong shapes and dtypes, empty arrays, NaN/inf entries, non-PSD metrics and costs, zero or
negative durations, bandwidths and variances. Each call must raise a ``ValueError`` naming the
argument or return a finite result (:func:`tests.reliability.api_cases.check`); warnings are
errors here, so a silent overflow in a cast fails too. ``scripts/fuzz.py`` runs many more.
"""

from __future__ import annotations

import pytest
from hypothesis import given

from tests.reliability import api_cases
from tests.reliability.fuzz_settings import suite_settings

pytestmark = pytest.mark.reliability

# cases per target; the shapes are fixed per target, so after the first few cases the calls
# reuse compiled programs (measured: the file takes ~25 s on one core, half of it compiling)
EXAMPLES = {
    "api.search": 50,
    "api.aico": 15,
    "api.gp": 25,
    "api.lwr": 25,
    "api.rollout": 20,
    "api.dmp": 30,
}  # scripts/fuzz.py runs 500 of each (results/reliability/fuzz.json)


@pytest.mark.parametrize("target", sorted(EXAMPLES))
def test_fuzz_api(target):
    @suite_settings(EXAMPLES[target])
    @given(api_cases.targets()[target])
    def probe(case):
        api_cases.check(case)

    probe()


def test_finite_difference_tell_returns_on_an_infinite_sample():
    """The fuzzer's hang: an inf sample reached LAPACK's least squares as NaN (inf · 0) and the
    call never returned. Eagerly the sample is refused; under jit the row is left out."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from mpjax.search import finite_difference as fd

    config = fd.Config(n=3, popsize=6)
    params = fd.default_params(config)
    state = fd.init(jax.random.PRNGKey(0), jnp.zeros(3), config, params)
    samples, state = fd.ask(jax.random.PRNGKey(1), state, config, params)
    samples = samples.at[2, 0].set(jnp.inf)
    with pytest.raises(ValueError, match="samples has 1 non-finite"):
        fd.tell(state, samples, jnp.sum(samples**2, axis=1), config, params)
    new, _ = jax.jit(fd.tell, static_argnums=3)(state, samples, jnp.sum(samples**2, axis=1), config, params)
    assert np.all(np.isfinite(np.asarray(new.mean)))
