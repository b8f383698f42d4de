"""Import shims for third-party libraries that need help to load here.

open3d 0.20's wheel links against libusb-1.0, which minimal systems lack; the
`libusb-package` wheel ships it, and loading it globally first lets open3d
import. Every package that needs open3d calls `import_open3d()`.
"""

from __future__ import annotations

import ctypes
from functools import cache


@cache
def import_open3d():
    """The open3d module, with libusb preloaded when the system has none."""
    try:
        import open3d

        return open3d
    except ImportError as exc:
        if "libusb" not in str(exc):
            raise
    import libusb_package

    ctypes.CDLL(str(libusb_package.get_library_path()), mode=ctypes.RTLD_GLOBAL)
    import open3d

    return open3d
