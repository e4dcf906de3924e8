"""Headless OpenGL back-end selection: EGL first, OSMesa as the fallback.

PyOpenGL fixes its platform when ``OpenGL`` is first imported, from the ``PYOPENGL_PLATFORM`` environment
variable, so the choice must be made before pyrender is imported and cannot be changed afterwards in the same
process. EGL is 3–4× faster than OSMesa even on Mesa's CPU rasteriser (llvmpipe) and is also the path to the
NVIDIA driver on GPU machines; OSMesa needs no device at all. ``auto`` probes EGL in a short child process
(≈0.1 s: a failed EGL initialisation cannot be undone in this one) and falls back to OSMesa.

The chosen back end is exported through ``PYOPENGL_PLATFORM``, so worker processes inherit it.
"""

from __future__ import annotations

import ctypes
import importlib.util
import logging
import os
import subprocess
import sys
from typing import NamedTuple

from pgr2m.errors import MissingExtraError, PGR2MError

__all__ = ["Backend", "BACKENDS", "BackendError", "select_backend", "current_backend", "DEBIAN_PACKAGES"]

log = logging.getLogger(__name__)

BACKENDS = ("egl", "osmesa")
DEBIAN_PACKAGES = {
    "egl": "libegl1 libegl-mesa0 libgbm1 libgl1-mesa-dri libgl1 libopengl0",
    "osmesa": "libosmesa6",
}
_LIBRARIES = {
    "egl": ("libEGL.so.1", "libEGL.so"),
    "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"),
}
ENV_VAR = "PGR2M_RENDER_BACKEND"  # auto | egl | osmesa; the --backend option and recipes override it
#: the render extra's packages (module names) that rendering imports
_PACKAGES = ("pyrender", "trimesh", "OpenGL", "PIL", "imageio_ffmpeg")

_EGL_PROBE = """
import os, ctypes
os.environ['PYOPENGL_PLATFORM'] = 'egl'
from OpenGL import EGL
from OpenGL.EGL.EXT.device_base import egl_get_devices
from OpenGL.raw.EGL.EXT.platform_device import EGL_PLATFORM_DEVICE_EXT
devices = egl_get_devices()
index = int(os.environ.get('EGL_DEVICE_ID', '0'))
dpy = EGL.eglGetPlatformDisplayEXT(EGL_PLATFORM_DEVICE_EXT, devices[index], None)
major, minor = EGL.EGLint(), EGL.EGLint()
assert EGL.eglInitialize(dpy, ctypes.pointer(major), ctypes.pointer(minor))
print(EGL.eglQueryString(dpy, EGL.EGL_VENDOR).decode(), len(devices))
EGL.eglTerminate(dpy)
"""


class BackendError(PGR2MError):
    """No headless OpenGL back end works; the message names the Debian packages to install."""


class Backend(NamedTuple):
    """The selected back end: ``name`` ('egl' | 'osmesa') and the driver vendor string when known."""

    name: str
    vendor: str


_SELECTED: Backend | None = None


def _library_loads(name: str) -> bool:
    for lib in _LIBRARIES[name]:
        try:
            ctypes.CDLL(lib)
            return True
        except OSError:
            continue
    return False


def _probe_egl() -> str | None:
    """Probe EGL in a child process: its vendor string when a display initialises, else None."""
    if not _library_loads("egl"):
        return None
    try:
        out = subprocess.run(
            [sys.executable, "-c", _EGL_PROBE],
            capture_output=True,
            text=True,
            timeout=60,
            env={**os.environ, "PYOPENGL_PLATFORM": "egl"},
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    if out.returncode != 0:
        log.info("EGL probe failed: %s", out.stderr.strip().splitlines()[-1:] or "")
        return None
    return out.stdout.strip() or "unknown"


def _missing_message(tried: list[str]) -> str:
    pkgs = " ".join(DEBIAN_PACKAGES[b] for b in tried)
    return (
        f"no headless OpenGL back end works (tried {', '.join(tried)}); on Debian/Ubuntu install "
        f"the system libraries with: sudo apt-get install -y {pkgs}"
    )


def _require_packages() -> None:
    """Fail with the install hint when a package of the render extra is missing.

    The packages are looked up, not imported: OpenGL must not be imported before the back end is chosen.
    """
    for name in _PACKAGES:
        try:
            found = importlib.util.find_spec(name) is not None
        except ImportError:
            found = False
        if not found:
            raise MissingExtraError(f"rendering needs the Python package '{name}', which is not installed; "
                                    "install it with pip install 'pgr2m[render]'")


def select_backend(prefer: str | None = None) -> Backend:
    """Choose the back end once per process and set ``PYOPENGL_PLATFORM`` accordingly.

    ``prefer`` is 'auto' (default; or the ``PGR2M_RENDER_BACKEND`` variable), 'egl' or 'osmesa'. Raises
    :class:`BackendError` when the requested back end cannot work, or when OpenGL was already imported
    for another platform.
    """
    global _SELECTED
    want = (prefer or os.environ.get(ENV_VAR) or "auto").lower()
    if want not in ("auto",) + BACKENDS:
        raise BackendError(f"unknown render back end {want!r}; expected auto, egl or osmesa")
    if _SELECTED is None:
        _require_packages()
    if _SELECTED is not None:
        if want not in ("auto", _SELECTED.name):
            raise BackendError(
                f"this process already renders with {_SELECTED.name}; the back end cannot change "
                f"once OpenGL is loaded (start a new process for {want})"
            )
        return _SELECTED
    preset = os.environ.get("PYOPENGL_PLATFORM", "").lower()
    if "OpenGL" in sys.modules:
        # OpenGL was imported already: its platform is fixed, whatever was asked
        if preset not in BACKENDS:
            preset = _loaded_platform()
        if preset not in BACKENDS:
            raise BackendError(
                "OpenGL was imported before pgr2m.render chose a back end "
                f"(PYOPENGL_PLATFORM={preset or 'unset'}); import pgr2m.render first or set "
                "PYOPENGL_PLATFORM=egl or osmesa"
            )
        if want not in ("auto", preset):
            raise BackendError(
                f"OpenGL is already loaded for {preset}; cannot switch to {want} in this process"
            )
        _SELECTED = Backend(preset, "unknown")
        return _SELECTED
    if want == "auto" and preset in BACKENDS:
        want = preset  # an inherited choice (a parent process or the user) is kept without probing again
        if want == "egl":
            _SELECTED = Backend("egl", "inherited")
            return _SELECTED
    if want in ("auto", "egl"):
        vendor = _probe_egl()
        if vendor is not None:
            _SELECTED = Backend("egl", vendor.split()[0] if vendor else "unknown")
        elif want == "egl":
            raise BackendError(_missing_message(["egl"]))
    if _SELECTED is None:
        if not _library_loads("osmesa"):
            raise BackendError(_missing_message(["egl", "osmesa"] if want == "auto" else ["osmesa"]))
        _SELECTED = Backend("osmesa", "Mesa")
    os.environ["PYOPENGL_PLATFORM"] = _SELECTED.name
    log.info("render back end: %s (%s)", _SELECTED.name, _SELECTED.vendor)
    return _SELECTED


def _loaded_platform() -> str:
    """Return the platform an already-imported PyOpenGL chose by itself ('egl', 'osmesa' or its class name)."""
    try:
        from OpenGL import platform
    except ImportError:
        return ""
    name = type(platform.PLATFORM).__name__.lower()
    return "egl" if name.startswith("egl") else "osmesa" if name.startswith("osmesa") else name


def current_backend() -> Backend | None:
    """Return the back end chosen in this process, or None before the first render."""
    return _SELECTED
