"""Start the SITL for tests and for `bridgescan simulate/demo`: in a background thread of
this process, or as a `python -m sim` subprocess.

    with Sitl(SimConfig(...)) as sitl:          # thread
        connect to f"udpout:{sitl.host}:{sitl.port}"
    with Sitl(config, subprocess=True) as sitl:  # separate process (no GIL sharing)
        ...
"""

from __future__ import annotations

import os
import re
import subprocess as sp
import sys
import tempfile
import threading
import time
from pathlib import Path

from sim.config import SimConfig
from sim.simulation import Simulation
from sim.state import SkyVisibility, StepListener

_LISTEN_RE = re.compile(r"listening on udp ([\d.]+):(\d+)")


class SitlError(RuntimeError):
    pass


class Sitl:
    def __init__(
        self,
        config: SimConfig | None = None,
        *,
        subprocess: bool = False,
        listeners: tuple[StepListener, ...] = (),
        sky_visibility: SkyVisibility | None = None,
        start_timeout_s: float = 60.0,
    ):
        self.config = config or SimConfig()
        if self.config.mavlink is None:
            raise SitlError("Sitl needs a MAVLink link (config.mavlink is None)")
        self.use_subprocess = subprocess
        if subprocess and (listeners or sky_visibility is not None):
            raise SitlError("listeners and sky_visibility need the in-process (thread) SITL")
        self.listeners = listeners
        self.sky_visibility = sky_visibility
        self.start_timeout_s = start_timeout_s
        self.simulation: Simulation | None = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._proc: sp.Popen | None = None
        self._cfg_dir: tempfile.TemporaryDirectory | None = None
        self._error: BaseException | None = None
        self.host, self.port = "", 0

    @property
    def address(self) -> tuple[str, int]:
        return self.host, self.port

    def start(self) -> Sitl:
        if self.use_subprocess:
            self._start_process()
        else:
            self._start_thread()
        return self

    def _start_thread(self) -> None:
        self.simulation = sim = Simulation(self.config, self.sky_visibility)
        for fn in self.listeners:
            sim.add_listener(fn)
        self.host, self.port = sim.address  # bound already: clients may connect at once

        def run() -> None:
            try:
                sim.run(self._stop)
            except BaseException as exc:  # surfaced by stop() and check()
                self._error = exc
            finally:
                sim.close()

        self._thread = threading.Thread(target=run, name="sitl", daemon=True)
        self._thread.start()

    def _start_process(self) -> None:
        self._cfg_dir = tempfile.TemporaryDirectory(prefix="sitl-")
        cfg_path = Path(self._cfg_dir.name) / "sim.yaml"
        self.config.to_yaml(cfg_path)
        cmd = [sys.executable, "-m", "sim", "--config", str(cfg_path)]
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        self._proc = sp.Popen(cmd, stdout=sp.PIPE, stderr=sp.STDOUT, text=True, env=env)
        deadline = time.monotonic() + self.start_timeout_s
        lines = []
        assert self._proc.stdout is not None
        while time.monotonic() < deadline:
            line = self._proc.stdout.readline()
            if not line:
                break
            lines.append(line)
            m = _LISTEN_RE.search(line)
            if m:
                self.host, self.port = m.group(1), int(m.group(2))
                threading.Thread(target=self._drain, daemon=True).start()
                return
        self.stop()
        raise SitlError("python -m sim did not start:\n" + "".join(lines[-20:]))

    def _drain(self) -> None:
        assert self._proc is not None and self._proc.stdout is not None
        for _ in self._proc.stdout:
            pass

    def check(self) -> None:
        """Raise if the simulation has died."""
        if self._error is not None:
            raise SitlError(f"simulation failed: {self._error!r}") from self._error
        if self._proc is not None and self._proc.poll() not in (None, 0):
            raise SitlError(f"python -m sim exited with {self._proc.returncode}")

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
            self._thread = None
        if self._proc is not None:
            if self._proc.poll() is None:
                self._proc.send_signal(2)  # SIGINT: the clean Ctrl-C path
                try:
                    self._proc.wait(timeout=10)
                except sp.TimeoutExpired:
                    self._proc.kill()
                    self._proc.wait(timeout=5)
            self._proc = None
        if self._cfg_dir is not None:
            self._cfg_dir.cleanup()
            self._cfg_dir = None

    def __enter__(self) -> Sitl:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
        if exc[0] is None:
            self.check()
