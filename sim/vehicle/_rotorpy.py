"""rotorpy's numpy quadrotor model, imported without torch.

`rotorpy.vehicles.multirotor` imports torch when it can (only for its batched GPU models,
which the simulator does not use), and torch takes seconds to import. Hide it during the
import unless it is loaded already; nothing else in the process is affected.
"""

from __future__ import annotations

import importlib
import sys


def _import_multirotor():
    hide = "torch" not in sys.modules
    if hide:
        sys.modules["torch"] = None  # makes `import torch` raise ImportError, which rotorpy catches
    try:
        return importlib.import_module("rotorpy.vehicles.multirotor")
    finally:
        if hide and sys.modules.get("torch", 0) is None:
            del sys.modules["torch"]


_multirotor = _import_multirotor()
Multirotor = _multirotor.Multirotor
quat_dot = _multirotor.quat_dot
