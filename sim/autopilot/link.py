"""UDP transport for the MAVLink server, with fault injection (packet loss, latency).

The server binds a port; every address it hears from becomes a peer (like ArduPilot SITL's
udpin); extra `out` addresses receive telemetry before they send anything (for clients that
listen, e.g. MAVSDK `udpin://`). Telemetry goes to every peer. Latency and loss are link
properties, so they run on the wall clock.
"""

from __future__ import annotations

import errno
import socket
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from pydantic import BaseModel, Field

Address = tuple[str, int]
MAX_DATAGRAM = 65535


class LinkFaults(BaseModel):
    loss_pct: float = Field(0.0, ge=0, le=100)  # each direction
    latency_ms: float = Field(0.0, ge=0, le=5000)  # each direction


@dataclass
class LinkStats:
    datagrams_in: int = 0
    datagrams_out: int = 0
    dropped_in: int = 0
    dropped_out: int = 0
    send_errors: int = 0


class UdpLink:
    PEER_TIMEOUT_S = 30.0  # forget a peer that has been silent this long (wall clock)

    def __init__(
        self, host: str, port: int, outs: list[Address], faults: LinkFaults, rng: np.random.Generator
    ):
        self.faults = faults
        self.rng = rng
        self.stats = LinkStats()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self.sock.bind((host, port))
        except OSError as exc:
            self.sock.close()
            raise OSError(exc.errno, f"cannot listen on udp {host}:{port}: {exc.strerror}") from exc
        self.sock.setblocking(False)
        self.address: Address = self.sock.getsockname()
        self._fixed_peers = list(outs)
        self._peers: dict[Address, float] = {}
        self._in_queue: deque[tuple[float, bytes, Address]] = deque()
        self._out_queue: deque[tuple[float, bytes, Address]] = deque()

    @property
    def peers(self) -> list[Address]:
        now = time.monotonic()
        live = [a for a, t in self._peers.items() if now - t < self.PEER_TIMEOUT_S]
        return self._fixed_peers + [a for a in live if a not in self._fixed_peers]

    def _lost(self) -> bool:
        return self.faults.loss_pct > 0 and self.rng.random() * 100.0 < self.faults.loss_pct

    def receive(self) -> list[tuple[bytes, Address]]:
        """Datagrams that have arrived (after the injected loss and latency)."""
        now = time.monotonic()
        while True:
            try:
                data, addr = self.sock.recvfrom(MAX_DATAGRAM)
            except BlockingIOError:
                break
            except OSError as exc:  # e.g. ICMP port unreachable surfaced on Linux
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET, errno.EHOSTUNREACH):
                    continue
                raise
            self.stats.datagrams_in += 1
            if self._lost():
                self.stats.dropped_in += 1
                continue
            self._peers[addr] = now
            self._in_queue.append((now + self.faults.latency_ms * 1e-3, data, addr))
        out = []
        while self._in_queue and self._in_queue[0][0] <= now:
            _, data, addr = self._in_queue.popleft()
            out.append((data, addr))
        return out

    def send(self, data: bytes, to: Address | None = None) -> None:
        """Send to one peer, or to all peers."""
        release = time.monotonic() + self.faults.latency_ms * 1e-3
        for addr in [to] if to is not None else self.peers:
            if self._lost():
                self.stats.dropped_out += 1
                continue
            if self.faults.latency_ms > 0:
                self._out_queue.append((release, data, addr))
            else:
                self._sendto(data, addr)

    def flush(self) -> None:
        """Send delayed datagrams whose time has come."""
        now = time.monotonic()
        while self._out_queue and self._out_queue[0][0] <= now:
            _, data, addr = self._out_queue.popleft()
            self._sendto(data, addr)

    def _sendto(self, data: bytes, addr: Address) -> None:
        try:
            self.sock.sendto(data, addr)
            self.stats.datagrams_out += 1
        except OSError:
            self.stats.send_errors += 1  # a peer that went away; never fatal

    def close(self) -> None:
        self.sock.close()
