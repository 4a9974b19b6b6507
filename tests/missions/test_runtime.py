"""The session's counters: what the link, the site and the master dropped, for the report."""

from dataclasses import replace

from teletwin.missions import Session, SessionConfig
from teletwin.scene import load_world


def test_link_counters_report_the_states_the_master_dropped() -> None:
    s = Session(load_world("smoke-lever"), seed=0, config=SessionConfig(delay_s=0.05))
    s.run_for(0.2)
    assert s.link_counters()["master_dropped"] == {}
    state = s.station.state
    assert state is not None
    # Three states stamped a second after they arrive: a site clock ahead of the master's.
    for k in range(3):
        s.link.site.send(replace(state, seq=10_000 + k, t_s=s.now_s + 1.0))
    s.run_for(0.2)
    counters = s.link_counters()
    assert counters["master_dropped"] == {"site_clock_ahead": 3}
    assert counters["master_decoder_dropped"] == {}  # decoded fine, dropped by the station
    assert s.station.state is not None and s.station.state.seq < 10_000  # the loop lived
