"""
An EGL context for headless accelerated OpenGL rendering on GPU devices.
"""
from OpenGL import error
from __future__ import annotations
import atexit as atexit
import ctypes as ctypes
import os as os
from . import egl_ext
__all__: list[str] = ['EGL', 'EGL_ATTRIBUTES', 'EGL_DISPLAY', 'GLContext', 'PYOPENGL_PLATFORM', 'atexit', 'create_initialized_egl_device_display', 'ctypes', 'egl_ext', 'error', 'os']
class GLContext:
    """
    An EGL context for headless accelerated OpenGL rendering on GPU devices.
    """
    def __del__(self):
        ...
    def __init__(self, max_width, max_height):
        ...
    def free(self):
        """
        Frees resources associated with this context.
        """
    def make_current(self):
        ...
def create_initialized_egl_device_display():
    """
    Creates an initialized EGL display directly on a device.
    """
EGL_ATTRIBUTES: tuple
EGL_DISPLAY = None
PYOPENGL_PLATFORM = None
EGL = egl_ext
