"""`--kernel target` over the bus equals the same run --no-bus up to the DBC's
quantisation, as the float64 kernels do (tests/system/test_bus_loop.py, the
same bound): the target's arithmetic changes nothing in the loop."""
from __future__ import annotations

import numpy as np
import pytest

from clutch_ilc.config.factory import make_plant
from clutch_ilc.learning.loop import DirectTrials, run_learning_on
from clutch_ilc.learning.methods import build_method, shared_setup
from clutch_ilc.tcu.session import BusTrials
from tests.system.test_bus_loop import ABS_NM, REL, rig_factory  # noqa: F401  (a fixture; cfg is tests/conftest.py's)


@pytest.fixture(scope="module")
def shared_target(cfg):  # noqa: F811
    return shared_setup(cfg, kernel="target")


@pytest.mark.slow
@pytest.mark.parametrize("method", ["norm-optimal", "plead", "proposed"])
def test_target_kernel_lockstep_equals_the_direct_loop(cfg, shared_target, rig_factory, method):  # noqa: F811
    n = 20
    s = build_method(cfg, method, kernel="target", shared=shared_target)
    direct = run_learning_on(DirectTrials(make_plant(cfg), s.observer), s.law, s.reference.torque,
                             s.reference.piston_position, s.u0, n)
    rig = rig_factory(shared_target[1])
    s = build_method(cfg, method, kernel="target", shared=shared_target)
    bus = run_learning_on(BusTrials(rig.tcu), s.law, s.reference.torque, s.reference.piston_position, s.u0, n)
    assert s.law.describe()["kernel_law"]["kernel"] == ("f32" if method == "norm-optimal" else "q")
    for key in ("max_error_nm", "rmse_nm"):
        d, b = np.array(getattr(direct, key)), np.array(getattr(bus, key))
        assert np.all(np.abs(b - d) <= ABS_NM + REL * d), (key, np.abs(b - d).max())
    assert not np.array_equal(bus.max_error_nm, direct.max_error_nm)  # the frames really quantise
