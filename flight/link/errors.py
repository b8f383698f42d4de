"""Errors of the MAVLink link; every message says what failed and where."""

from __future__ import annotations


class LinkError(RuntimeError):
    """Something on the link went wrong."""


class LinkLostError(LinkError):
    """No heartbeat (or no answer) from the vehicle for longer than allowed."""


class CommandFailedError(LinkError):
    """A COMMAND_LONG was refused or never acknowledged."""

    def __init__(self, command: str, result: str, detail: str = ""):
        self.command = command
        self.result = result
        super().__init__(f"{command}: {result}" + (f" ({detail})" if detail else ""))


class MissionTransferError(LinkError):
    """A mission, fence or rally upload or download did not complete."""

    def __init__(self, what: str, message: str, seq: int | None = None):
        self.what = what
        self.seq = seq
        super().__init__(f"{what}: {message}")


class MissionRejectedError(MissionTransferError):
    """The vehicle refused an item (MISSION_ACK with an error)."""


class PreflightError(LinkError):
    """One or more preflight checks failed; nothing was flown."""

    def __init__(self, failures: list[str]):
        self.failures = failures
        super().__init__("preflight checks failed: " + "; ".join(failures))
