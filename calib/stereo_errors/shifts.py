"""Exact sub-pixel image shifts and warps used to synthesise stereo pairs
with known disparity / misalignment and to apply pre-warps.

Fourier shifts are exact for band-limited images; each row (or column) is
mirror-extended before the FFT so the periodic extension has no jump at the
borders (no wrap-around ringing).
"""
from __future__ import annotations

import cv2
import numpy as np

__all__ = ["shift_rows", "shift_cols", "warp_remap"]


def _fourier_shift_lastaxis(a: np.ndarray, s: np.ndarray) -> np.ndarray:
    """out[..., x] = a[..., x + s[...]] along the last axis (float64)."""
    n = a.shape[-1]
    ext = np.concatenate([a, a[..., ::-1]], axis=-1)  # symmetric extension, period 2n
    f = np.fft.rfft(ext, axis=-1)
    k = np.fft.rfftfreq(2 * n)  # cycles / sample
    phase = np.exp(2j * np.pi * k[None, :] * np.asarray(s, float).reshape(-1, 1))
    if (2 * n) % 2 == 0:
        # the Nyquist bin of a real signal cannot carry a phase: keep it real
        phase[:, -1] = np.cos(np.pi * np.asarray(s, float).reshape(-1))
    out = np.fft.irfft(f * phase, n=2 * n, axis=-1)
    return out[..., :n]


def shift_rows(img: np.ndarray, shift: float | np.ndarray) -> np.ndarray:
    """Horizontal sub-pixel shift per row: ``out(x, y) = img(x + shift[y], y)``.

    img: (H, W) grey image (any numeric dtype). shift: scalar or (H,) px.
    Returns float64 (H, W) in the units of img. A pair (img, out) then has
    disparity d = shift[y] in the package's convention (R(x) = L(x + d)).
    """
    a = np.asarray(img, dtype=np.float64)
    s = np.broadcast_to(np.asarray(shift, float), (a.shape[0],))
    return _fourier_shift_lastaxis(a, s)


def shift_cols(img: np.ndarray, shift: float | np.ndarray) -> np.ndarray:
    """Vertical sub-pixel shift per column: ``out(x, y) = img(x, y + shift[x])``.

    img: (H, W). shift: scalar or (W,) px. Returns float64 (H, W). A pair
    (img, out) then has misalignment eps = shift (R(x, y) = L(x, y + eps)).
    """
    a = np.asarray(img, dtype=np.float64)
    s = np.broadcast_to(np.asarray(shift, float), (a.shape[1],))
    return _fourier_shift_lastaxis(a.T, s).T


def warp_remap(img: np.ndarray, dx: np.ndarray | float, dy: np.ndarray | float) -> np.ndarray:
    """General warp ``out(x, y) = img(x + dx(x, y), y + dy(x, y))`` by cv2.remap
    (Lanczos-4, replicated borders).

    img: (H, W); dx, dy: scalars or (H, W) px. Returns float32 (H, W).
    """
    a = np.asarray(img, dtype=np.float32)
    h, w = a.shape
    xs, ys = np.meshgrid(np.arange(w, dtype=np.float32), np.arange(h, dtype=np.float32))
    mx = (xs + np.asarray(dx, np.float32)).astype(np.float32)
    my = (ys + np.asarray(dy, np.float32)).astype(np.float32)
    return cv2.remap(a, mx, my, cv2.INTER_LANCZOS4, borderMode=cv2.BORDER_REPLICATE)
