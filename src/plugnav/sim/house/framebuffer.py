"""An off-screen OpenGL render target for observation frames: multisampled 8-bit colour and 24-bit depth."""

from __future__ import annotations

import ctypes
from types import ModuleType
from typing import Any

import numpy as np

from plugnav.errors import PlugnavError


class FrameBuffer:
    """An off-screen target with 8-bit colour: what ``render_obs`` needs (``bind``, ``resolve``, size).

    MiniWorld's own ``FrameBuffer`` renders into RGBA32F textures and converts floats on every read,
    ~2 ms of llvmpipe CPU per frame at 256 x 256 before anything is drawn. This one keeps RGBA8 colour
    and a 24-bit depth buffer (MiniWorld's is 16-bit), both multisampled, resolved into plain
    renderbuffers; depth is resolved only when asked for.
    """

    def __init__(self, gl: ModuleType, width: int, height: int, samples: int) -> None:
        self.width, self.height = width, height
        self._gl = gl
        most = gl.GLint(0)
        gl.glGetIntegerv(gl.GL_MAX_SAMPLES, ctypes.byref(most))
        samples = max(1, min(samples, most.value))
        self.multi_fbo = self._target(samples)
        self.final_fbo = self._target(0)
        self._rgb = np.empty((height, width, 3), dtype=np.uint8)
        self._depth = np.empty((height, width), dtype=np.float32)

    def _target(self, samples: int) -> Any:
        gl = self._gl
        fbo = gl.GLuint(0)
        gl.glGenFramebuffers(1, ctypes.byref(fbo))
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, fbo)
        for attachment, fmt in (
            (gl.GL_COLOR_ATTACHMENT0, gl.GL_RGBA8),
            (gl.GL_DEPTH_ATTACHMENT, gl.GL_DEPTH_COMPONENT24),
        ):
            buffer = gl.GLuint(0)
            gl.glGenRenderbuffers(1, ctypes.byref(buffer))
            gl.glBindRenderbuffer(gl.GL_RENDERBUFFER, buffer)
            if samples:
                gl.glRenderbufferStorageMultisample(gl.GL_RENDERBUFFER, samples, fmt, self.width, self.height)
            else:
                gl.glRenderbufferStorage(gl.GL_RENDERBUFFER, fmt, self.width, self.height)
            gl.glFramebufferRenderbuffer(gl.GL_FRAMEBUFFER, attachment, gl.GL_RENDERBUFFER, buffer)
        status = gl.glCheckFramebufferStatus(gl.GL_FRAMEBUFFER)
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        if status != gl.GL_FRAMEBUFFER_COMPLETE:
            raise PlugnavError(f"OpenGL frame buffer {self.width}x{self.height} incomplete (status {status:#x})")
        return fbo

    def bind(self) -> None:
        gl = self._gl
        gl.glEnable(gl.GL_MULTISAMPLE)
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, self.multi_fbo)
        gl.glViewport(0, 0, self.width, self.height)

    def _blit(self, mask: int) -> None:
        gl = self._gl
        gl.glBindFramebuffer(gl.GL_READ_FRAMEBUFFER, self.multi_fbo)
        gl.glBindFramebuffer(gl.GL_DRAW_FRAMEBUFFER, self.final_fbo)
        w, h = self.width, self.height
        gl.glBlitFramebuffer(0, 0, w, h, 0, 0, w, h, mask, gl.GL_NEAREST)
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, self.final_fbo)
        gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)

    def resolve(self) -> np.ndarray:
        """The rendered RGB image, ``(H, W, 3)`` uint8, top row first (a fresh array)."""
        gl = self._gl
        self._blit(gl.GL_COLOR_BUFFER_BIT)
        data = self._rgb.ctypes.data_as(ctypes.POINTER(gl.GLubyte))
        gl.glReadPixels(0, 0, self.width, self.height, gl.GL_RGB, gl.GL_UNSIGNED_BYTE, data)
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        return self._rgb[::-1].copy()  # OpenGL's rows run bottom-up

    def depth_metres(self, z_near: float, z_far: float) -> np.ndarray:
        """Planar z-distance in metres of the last frame, ``(H, W)`` float32, top row first."""
        gl = self._gl
        self._blit(gl.GL_DEPTH_BUFFER_BIT)
        data = self._depth.ctypes.data_as(ctypes.POINTER(gl.GLfloat))
        gl.glReadPixels(0, 0, self.width, self.height, gl.GL_DEPTH_COMPONENT, gl.GL_FLOAT, data)
        gl.glBindFramebuffer(gl.GL_FRAMEBUFFER, 0)
        clip = self._depth[::-1].astype(np.float64) * 2.0 - 1.0  # window depth [0, 1] -> NDC [-1, 1]
        metres = 2.0 * z_far * z_near / ((z_far + z_near) - clip * (z_far - z_near))
        return metres.astype(np.float32)
