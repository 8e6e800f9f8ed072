"""`_core.Controller` implements the controller protocol: ``fresh()`` gives a controller that
behaves as a newly constructed one (without the spent marks), ``stateful`` says whether a run
needs it, and ``reset()`` works on every controller."""

from __future__ import annotations

import numpy as np
import pytest

from mbilqr import _core


def _memory(seed: int = 0, n: int = 300) -> _core.Memory:
    rng = np.random.default_rng(seed)
    states = rng.uniform(-2.0, 2.0, (n, 3))
    return _core.Memory.from_arrays(
        states,
        rng.uniform(-0.4, 0.4, (n, 1)),
        rng.normal(size=(n, 1, 3)),
        ti_gains=rng.normal(size=(n, 1, 3)),
        ti_controls=rng.uniform(-0.5, 0.5, (n, 1)),
        lower=[-0.4],
        upper=[0.4],
        weights=[1.0, 2.0, 0.5],
    )


SETTINGS = [
    {"variant": v, "k": k, "kernel": kernel, "bandwidth": bw, "single_use": su}
    for v in _core.VARIANTS
    for (k, kernel, bw) in [(1, "mean", None), (3, "gaussian", 0.7)]
    for su in (False, True)
]


@pytest.mark.parametrize("settings", SETTINGS, ids=lambda s: "-".join(map(str, s.values())))
def test_fresh_behaves_as_a_new_controller(settings: dict) -> None:
    memory = _memory()
    states = np.random.default_rng(1).uniform(-2.5, 2.5, (700, 3))
    used = _core.Controller(memory, **settings)
    for x in states[:40]:
        used(x)
    fresh = used.fresh()
    new = _core.Controller(memory, **settings)
    assert fresh.used.size == 0
    for x in states[40:240]:
        assert np.array_equal(fresh(x), new(x))
    np.testing.assert_array_equal(fresh.used, new.used)
    assert np.array_equal(fresh.fresh().batch(states), new.fresh().batch(states))
    for name in ("variant", "k", "kernel", "bandwidth", "single_use", "stateful"):
        assert getattr(fresh, name) == getattr(new, name)
    assert fresh.memory.to_bytes() == memory.to_bytes()
    if settings["single_use"]:
        assert used.used.size == 40 * settings["k"], "the original keeps its marks"


@pytest.mark.parametrize("single_use", [False, True])
def test_stateful_is_single_use_and_reset_always_works(single_use: bool) -> None:
    ctrl = _memory().controller("A", single_use=single_use)
    assert ctrl.stateful is single_use
    x = np.zeros(3)
    first = ctrl(x)
    ctrl.reset()
    assert np.array_equal(ctrl(x), first)
    assert ctrl.used.size == int(single_use)


def test_name_registries_parse() -> None:
    assert _core.VARIANTS == ("A", "C-TD", "C-TI", "C-TI-FF")
    assert _core.KERNELS == ("mean", "gaussian")
    assert _core.FORWARD_PASSES == ("auto", "linear")
    memory = _memory()
    for variant in _core.VARIANTS:
        assert memory.controller(variant).variant == variant
    default = memory.controller()
    assert (default.variant, default.k, default.kernel, default.bandwidth) == (
        "C-TI",
        1,
        "mean",
        None,
    )
    assert default.stateful is False
    from mbilqr import errors

    with pytest.raises(errors.InvalidArgumentError, match="C-TI-FF"):
        memory.controller("B")
    with pytest.raises(errors.InvalidArgumentError, match="gaussian"):
        memory.controller(kernel="box")
    with pytest.raises(errors.InvalidArgumentError):
        memory.controller(kernel="gaussian")
