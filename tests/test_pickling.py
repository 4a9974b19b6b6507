"""Frozen scenes, worlds and messages survive pickling (the console's site process)."""

import pickle
from types import MappingProxyType

import numpy as np

from teletwin.geometry import SE3
from teletwin.link.messages import Event, SiteState
from teletwin.scene import load_world


def test_a_world_round_trips_with_read_only_mappings():
    world = load_world("space-ball")
    back = pickle.loads(pickle.dumps(world))
    assert back.errors == world.errors
    assert isinstance(back.errors, MappingProxyType)
    assert back.scene.parameters == world.scene.parameters
    assert isinstance(back.scene.objects, MappingProxyType)
    assert back.true_scene().parameters == world.true_scene().parameters


def test_messages_round_trip_and_stay_frozen():
    state = SiteState(
        seq=3,
        t_s=1.5,
        q_rad=np.array([0.1, 0.2, 0.3, 0.4]),
        qd_rad_per_s=np.zeros(4),
        T_world_ee=SE3.identity(),
        gripper_opening_m=0.05,
        finger_force_n=np.array([1.0, 2.0]),
        wrist_wrench_n_nm=np.zeros(6),
        task_state={"lever.angle_rad": 0.3, "fan.on": True},
    )
    back = pickle.loads(pickle.dumps(state))
    assert back.task_state == {"lever.angle_rad": 0.3, "fan.on": True}
    assert isinstance(back.task_state, MappingProxyType)
    assert np.array_equal(back.q_rad, state.q_rad)
    assert not back.q_rad.flags.writeable
    ev = pickle.loads(pickle.dumps(Event(seq=1, t_s=2.0, name="grasp", data={"object": "ball"})))
    assert (ev.name, dict(ev.data)) == ("grasp", {"object": "ball"})
