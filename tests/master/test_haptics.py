import math

import numpy as np
import pytest

from teletwin.clock import SimClock
from teletwin.errors import MasterError
from teletwin.master.haptics import HandController, SimulatedHandController


def test_scripted_position_follows_the_clock():
    clock = SimClock()
    device = SimulatedHandController(
        clock, max_force_n=5.0, script=lambda t: ((0.1 * t, 0.0, 0.2), 0.02 + 0.01 * t)
    )
    clock.set(2.0)
    np.testing.assert_allclose(device.read_position(), [0.2, 0.0, 0.2])
    assert device.read_gripper() == pytest.approx(0.04)
    assert isinstance(device, HandController)


def test_set_position_and_read_back_a_copy():
    device = SimulatedHandController(SimClock(), max_force_n=5.0)
    device.set_position([1.0, 2.0, 3.0])
    p = device.read_position()
    p[0] = 9.0  # the caller's copy; the device is unchanged
    np.testing.assert_allclose(device.read_position(), [1.0, 2.0, 3.0])


def test_forces_are_saturated_to_the_device_maximum_and_recorded():
    clock = SimClock()
    device = SimulatedHandController(clock, max_force_n=5.0)
    device.send_force([1.0, 0.0, 0.0], grip_force_n=2.0)
    clock.advance(0.001)
    device.send_force([6.0, 8.0, 0.0], grip_force_n=12.0)  # |F| = 10 N > 5 N
    first, second = device.records
    assert not first.saturated and first.t_s == 0.0
    assert second.saturated and second.t_s == pytest.approx(0.001)
    np.testing.assert_allclose(second.rendered_n, [3.0, 4.0, 0.0])  # direction kept
    assert second.grip_force_n == 5.0
    np.testing.assert_allclose(device.last_force_n, [3.0, 4.0, 0.0])


def test_record_buffer_is_bounded():
    device = SimulatedHandController(SimClock(), max_force_n=1.0, max_records=3)
    for k in range(10):
        device.send_force([0.0, 0.0, 0.01 * k])
    assert [r.requested_n[2] for r in device.records] == pytest.approx([0.07, 0.08, 0.09])


@pytest.mark.parametrize(
    "call",
    [
        lambda d: d.send_force([math.nan, 0.0, 0.0]),
        lambda d: d.send_force([1.0, 0.0]),
        lambda d: d.set_position([0.0, math.inf, 0.0]),
        lambda d: d.set_gripper(-0.01),
    ],
)
def test_bad_values_never_reach_the_device(call):
    device = SimulatedHandController(SimClock(), max_force_n=1.0)
    with pytest.raises(MasterError):
        call(device)
    assert len(device.records) == 0


def test_rejects_non_positive_maximum():
    with pytest.raises(MasterError, match="max_force_n"):
        SimulatedHandController(SimClock(), max_force_n=0.0)
