"""The vehicle side of the MAVLink mission protocol (mission, fence and rally lists):
upload with MISSION_COUNT / MISSION_REQUEST_INT / MISSION_ITEM_INT / MISSION_ACK (and the
older float MISSION_REQUEST / MISSION_ITEM), download, clear.

A new list replaces the stored one only when the upload completes; an upload that stalls is
retried (MISSION_REQUEST resent) and then cancelled, leaving the stored list untouched.
Retries run on the wall clock: they are about the link, not the flight.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import ardupilotmega as mav

from sim.autopilot.link import Address
from sim.autopilot.mission import (
    MAX_ITEMS,
    MissionItem,
    MissionStore,
    MissionType,
    MissionValidationError,
    validate_item,
)


@dataclass
class _Upload:
    peer: Address
    sysid: int
    compid: int
    mission_type: MissionType
    count: int
    items: list[MissionItem] = field(default_factory=list)
    use_int: bool = True
    last_activity: float = 0.0
    retries: int = 0


@dataclass
class _Done:
    peer: Address
    mission_type: MissionType
    last_seq: int
    at: float


class MissionTransfer:
    RETRY_S = 0.6
    MAX_RETRIES = 10
    DONE_MEMORY_S = 5.0  # answer a repeated last item with the final ACK again

    def __init__(
        self,
        store: MissionStore,
        send: Callable[[mav.MAVLink_message, Address | None], None],
        on_replaced: Callable[[MissionType], None],
        home_item: Callable[[], MissionItem],
    ):
        self.store = store
        self.send = send
        self.on_replaced = on_replaced
        self.home_item = home_item
        self.upload: _Upload | None = None
        self._done: _Done | None = None
        self.uploads_completed = 0

    # ------------------------------------------------------------------ helpers
    def _ack(self, peer: Address, sysid: int, compid: int, mission_type: int, result: int) -> None:
        self.send(mav.MAVLink_mission_ack_message(sysid, compid, result, mission_type), peer)

    def _request(self, up: _Upload) -> None:
        seq = len(up.items)
        cls = mav.MAVLink_mission_request_int_message if up.use_int else mav.MAVLink_mission_request_message
        self.send(cls(up.sysid, up.compid, seq, up.mission_type), up.peer)
        up.last_activity = time.monotonic()

    def download_items(self, mission_type: MissionType) -> list[MissionItem]:
        items = list(self.store.items(mission_type))
        if mission_type is MissionType.MISSION:
            items = [self.home_item(), *items[1:]]  # item 0 is always home
        return items

    @staticmethod
    def _mission_type(msg) -> MissionType | None:
        try:
            return MissionType(getattr(msg, "mission_type", 0))
        except ValueError:
            return None

    # ------------------------------------------------------------------ upload
    def on_count(self, msg, peer: Address) -> None:
        mtype = self._mission_type(msg)
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if mtype is None:
            self._ack(peer, sysid, compid, getattr(msg, "mission_type", 0), mav.MAV_MISSION_UNSUPPORTED)
            return
        up = self.upload
        if up is not None and up.peer != peer:
            self._ack(peer, sysid, compid, mtype, mav.MAV_MISSION_DENIED)  # busy with another GCS
            return
        if up is not None and up.mission_type == mtype and up.count == msg.count and not up.items:
            self._request(up)  # a repeated COUNT: our first request was lost
            return
        if msg.count == 0:
            self.upload = None
            self.store.clear(mtype)
            self.on_replaced(mtype)
            self._ack(peer, sysid, compid, mtype, mav.MAV_MISSION_ACCEPTED)
            return
        if msg.count > MAX_ITEMS:
            self.upload = None
            self._ack(peer, sysid, compid, mtype, mav.MAV_MISSION_NO_SPACE)
            return
        self.upload = _Upload(peer, sysid, compid, mtype, msg.count)
        self._done = None
        self._request(self.upload)

    def on_item(self, msg, peer: Address, is_int: bool) -> None:
        up = self.upload
        mtype = self._mission_type(msg)
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if up is None or up.peer != peer:
            d = self._done
            if (
                d is not None
                and d.peer == peer
                and mtype == d.mission_type
                and msg.seq == d.last_seq
                and time.monotonic() - d.at < self.DONE_MEMORY_S
            ):
                self._ack(peer, sysid, compid, d.mission_type, mav.MAV_MISSION_ACCEPTED)  # our ACK was lost
            return
        if mtype != up.mission_type:
            self._ack(peer, sysid, compid, getattr(msg, "mission_type", 0), mav.MAV_MISSION_INVALID)
            return
        if not is_int:
            up.use_int = False  # a legacy client: keep asking with MISSION_REQUEST
        expected = len(up.items)
        if msg.seq != expected:
            self._request(up)  # duplicate or out of order: ask again for what we need
            return
        item = _item_from_msg(msg, is_int)
        try:
            validate_item(item, up.mission_type)
        except MissionValidationError as exc:
            self.upload = None
            self._ack(peer, sysid, compid, up.mission_type, exc.result)
            return
        up.items.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            self._request(up)
            return
        self.store.replace(up.mission_type, up.items)
        self.upload = None
        self._done = _Done(peer, up.mission_type, up.count - 1, time.monotonic())
        self.uploads_completed += 1
        self.on_replaced(up.mission_type)
        self._ack(peer, sysid, compid, up.mission_type, mav.MAV_MISSION_ACCEPTED)

    def poll(self) -> None:
        """Resend a stalled request; give up after MAX_RETRIES."""
        up = self.upload
        if up is None or time.monotonic() - up.last_activity < self.RETRY_S:
            return
        up.retries += 1
        if up.retries > self.MAX_RETRIES:
            self.upload = None
            self._ack(up.peer, up.sysid, up.compid, up.mission_type, mav.MAV_MISSION_OPERATION_CANCELLED)
            return
        self._request(up)

    # ------------------------------------------------------------------ download, clear, ack
    def on_request_list(self, msg, peer: Address) -> None:
        mtype = self._mission_type(msg)
        if mtype is None:
            self._ack(
                peer,
                msg.get_srcSystem(),
                msg.get_srcComponent(),
                getattr(msg, "mission_type", 0),
                mav.MAV_MISSION_UNSUPPORTED,
            )
            return
        n = len(self.download_items(mtype))
        self.send(
            mav.MAVLink_mission_count_message(msg.get_srcSystem(), msg.get_srcComponent(), n, mtype), peer
        )

    def on_request(self, msg, peer: Address, is_int: bool) -> None:
        mtype = self._mission_type(msg)
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if mtype is None:
            return
        items = self.download_items(mtype)
        if not 0 <= msg.seq < len(items):
            self._ack(peer, sysid, compid, mtype, mav.MAV_MISSION_INVALID_SEQUENCE)
            return
        it = items[msg.seq]
        if is_int:
            out = mav.MAVLink_mission_item_int_message(
                sysid,
                compid,
                it.seq,
                it.frame,
                it.command,
                it.current,
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                it.x,
                it.y,
                it.z,
                mtype,
            )
        else:
            out = mav.MAVLink_mission_item_message(
                sysid,
                compid,
                it.seq,
                it.frame,
                it.command,
                it.current,
                it.autocontinue,
                it.param1,
                it.param2,
                it.param3,
                it.param4,
                it.x * 1e-7,
                it.y * 1e-7,
                it.z,
                mtype,
            )
        self.send(out, peer)

    def on_clear_all(self, msg, peer: Address) -> None:
        mtype = self._mission_type(msg)
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if mtype is None:
            self._ack(peer, sysid, compid, getattr(msg, "mission_type", 0), mav.MAV_MISSION_UNSUPPORTED)
            return
        if self.upload is not None and self.upload.mission_type == mtype:
            self.upload = None
        self.store.clear(mtype)
        self.on_replaced(mtype)
        self._ack(peer, sysid, compid, mtype, mav.MAV_MISSION_ACCEPTED)

    def on_ack(self, msg, peer: Address) -> None:
        """A GCS ACK ends a download (nothing to keep) or cancels our upload."""
        up = self.upload
        if up is not None and up.peer == peer and msg.type != mav.MAV_MISSION_ACCEPTED:
            self.upload = None


def _item_from_msg(msg, is_int: bool) -> MissionItem:
    if is_int:
        x, y = int(msg.x), int(msg.y)
    else:
        x = round(msg.x * 1e7) if abs(msg.x) <= 1000 else 0
        y = round(msg.y * 1e7) if abs(msg.y) <= 1000 else 0
    return MissionItem(
        seq=msg.seq,
        frame=msg.frame,
        command=msg.command,
        current=msg.current,
        autocontinue=msg.autocontinue,
        param1=float(msg.param1),
        param2=float(msg.param2),
        param3=float(msg.param3),
        param4=float(msg.param4),
        x=x,
        y=y,
        z=float(msg.z),
        mission_type=getattr(msg, "mission_type", 0),
    )
