"""One commander at a time: the site's arbitration (teletwin.link.control)."""

from __future__ import annotations

from teletwin.geometry import SE3
from teletwin.link import (
    CONTROL_COMMANDER,
    CONTROL_RELEASE,
    CONTROL_REQUEST,
    NO_SESSION,
    Command,
    Commander,
    ControlArbiter,
    Event,
    parse_commander,
)
from teletwin.link.control import AnnouncedCommander, commander_tag


def _req(sid: int, name: str, epoch: int) -> Event:
    return Event(
        seq=0,
        t_s=0.0,
        name=CONTROL_REQUEST,
        data={"session_id": sid, "name": name, "site_epoch": epoch},
    )


def _cmd(sid: int) -> Command:
    return Command(
        seq=0, t_s=0.0, expires_s=1.0, T_world_ee_target=SE3.identity(), gripper_target_m=0.0,
        session_id=sid,
    )  # fmt: skip


def test_the_first_request_is_granted_and_a_live_commander_is_never_displaced() -> None:
    a = ControlArbiter(site_epoch=7)
    assert a.commander is None and not a.allows(_cmd(1))
    assert a.handle(_req(1, "ann", 7)) is True
    assert a.commander == Commander(1, "ann") and a.allows(_cmd(1))
    assert a.handle(_req(1, "ann", 7)) is False  # asking again changes nothing
    assert a.handle(_req(2, "bo", 7)) is False
    assert a.refused["busy"] == 1 and a.commander == Commander(1, "ann")
    assert not a.allows(_cmd(2)) and a.refused["not_commander"] == 2
    # Hand-over is explicit: the commander releases, then the other asks.
    rel = Event(seq=1, t_s=0.0, name=CONTROL_RELEASE, data={"session_id": 2})
    assert a.handle(rel) is False and a.refused["not_commander_release"] == 1
    rel = Event(seq=2, t_s=0.0, name=CONTROL_RELEASE, data={"session_id": 1})
    assert a.handle(rel) is True and a.commander is None
    assert a.handle(_req(2, "bo", 7)) is True and a.commander == Commander(2, "bo")
    assert a.changes == 3


def test_a_request_for_another_epoch_or_malformed_is_refused() -> None:
    a = ControlArbiter(site_epoch=7)
    assert a.handle(_req(1, "ann", 8)) is False and a.refused["wrong_epoch"] == 1
    for data in (
        {"session_id": "1", "name": "ann", "site_epoch": 7},
        {"session_id": 1, "name": "", "site_epoch": 7},
        {"session_id": -5, "name": "ann", "site_epoch": 7},
        {"session_id": True, "name": "ann", "site_epoch": 7},
        {"session_id": 1, "name": "ann"},
    ):
        assert a.handle(Event(seq=0, t_s=0.0, name=CONTROL_REQUEST, data=data)) is False
    assert a.refused["bad_request"] == 5 and a.commander is None


def test_a_commander_that_went_away_frees_the_site() -> None:
    a = ControlArbiter(site_epoch=1)
    a.handle(_req(1, "ann", 1))
    assert a.gone("bo") is False and a.commander is not None
    assert a.gone("ann") is True and a.commander is None
    assert a.handle(_req(2, "bo", 1)) is True


def test_the_announcement_parses_back_and_a_bad_one_is_none() -> None:
    a = ControlArbiter()
    assert 0 <= a.site_epoch < 2**62 and ControlArbiter().site_epoch != a.site_epoch
    view = parse_commander(a.announcement(seq=3, t_s=1.5))
    assert view is not None and view.commander is None and view.site_epoch == a.site_epoch
    a.handle(_req(2**62 + 3, "ann", a.site_epoch))
    view = parse_commander(a.announcement(seq=4, t_s=2.0))
    tag = commander_tag(2**62 + 3, a.site_epoch)
    assert view is not None and view.commander == AnnouncedCommander(tag, "ann")
    assert view.commands(2**62 + 3) and not view.commands(NO_SESSION) and view.t_s == 2.0
    assert not view.commands(2**62 + 2) and not view.commands(tag)
    for data in (
        {"commander_tag": 1.5, "name": "x", "site_epoch": 1},
        {"session_id": 1, "name": "x", "site_epoch": 1},  # the old field: not a commander
    ):
        bad = Event(seq=0, t_s=0.0, name=CONTROL_COMMANDER, data=data)
        assert parse_commander(bad) is None


def test_the_announcement_does_not_give_the_commanders_session_away() -> None:
    # Every master hears the announcement; the session id is what lets a command, a release
    # or a smoke request act as the commander's, so it must not be in it.
    a = ControlArbiter(site_epoch=12345)
    sid = 2**62 + 3
    assert a.handle(_req(sid, "ann", 12345))
    data = a.announcement(seq=0, t_s=0.0).data
    assert sid not in data.values() and "session_id" not in data
    tag = commander_tag(sid, 12345)
    assert data["commander_tag"] == tag and 0 <= tag < 2**63
    # keyed with the epoch: the same session has another tag on a site process after this one
    assert commander_tag(sid, 12346) != tag and commander_tag(sid + 1, 12345) != tag
    # the tag is no session id: a command or a release stamped with it is not the commander's
    assert not a.allows(_cmd(tag))
    rel = Event(seq=1, t_s=0.0, name=CONTROL_RELEASE, data={"session_id": tag})
    assert a.handle(rel) is False and a.commander == Commander(sid, "ann")
    assert parse_commander(Event(seq=0, t_s=0.0, name="other")) is None
