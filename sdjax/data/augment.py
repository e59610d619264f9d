"""Monodepth2's augmentation of a snippet: horizontal flip (with K) and colour jitter."""

from __future__ import annotations

import cv2
import numpy as np

#: Monodepth2's colour jitter ranges (torchvision ``ColorJitter(0.2, 0.2, 0.2, 0.1)``).
BRIGHTNESS, CONTRAST, SATURATION, HUE = 0.2, 0.2, 0.2, 0.1


def _gray(images: np.ndarray) -> np.ndarray:
    return (images @ np.array([0.299, 0.587, 0.114], np.float32))[..., None]


def color_jitter(images: np.ndarray, *, brightness: float, contrast: float, saturation: float, hue: float) -> np.ndarray:
    """Monodepth2's colour augmentation with one draw for all frames: ``[..., H, W, 3]``.

    Factors as torchvision's: brightness and contrast and saturation multiply (contrast
    around each image's mean grey, saturation around each pixel's grey), ``hue`` rotates the
    hue by that fraction of a turn; the result is clipped to [0, 1] after each. Fixed order
    (torchvision shuffles it per call).
    """
    x = np.clip(images * brightness, 0, 1)
    mean = _gray(x).mean(axis=(-3, -2), keepdims=True)
    x = np.clip((x - mean) * contrast + mean, 0, 1)
    g = _gray(x)
    x = np.clip((x - g) * saturation + g, 0, 1).astype(np.float32)
    if hue:
        flat = x.reshape(-1, *x.shape[-3:])
        hsv = np.stack([cv2.cvtColor(f, cv2.COLOR_RGB2HSV) for f in flat])
        hsv[..., 0] = np.mod(hsv[..., 0] + 360.0 * hue, 360.0)
        x = np.stack([cv2.cvtColor(f, cv2.COLOR_HSV2RGB) for f in hsv]).reshape(x.shape)
    return np.clip(x, 0, 1).astype(np.float32)


def flip_snippet(images: np.ndarray, semantics: np.ndarray, K: np.ndarray):
    """Mirrors a snippet left-right: ``images [F, H, W, 3]``, ``semantics [F, H, W]``, and K's
    principal point (pixel centres at integers: ``cx -> W - 1 - cx``). The poses that
    explain the flipped video are the mirrored ones, ``diag(-1, 1, 1, 1) T diag(-1, 1, 1, 1)``."""
    W = images.shape[-2]
    K = K.copy()
    K[0, 2] = W - 1 - K[0, 2]
    return images[..., ::-1, :].copy(), semantics[..., ::-1].copy(), K


def augment(images, semantics, K, rng: np.random.Generator, *, flip: bool, jitter: bool) -> dict:
    """Monodepth2's augmentation of one snippet: each with probability 1/2, a horizontal flip
    (images, semantics, K) and a colour jitter of the network inputs only."""
    do_flip, do_jitter = rng.random() < 0.5, rng.random() < 0.5
    factors = dict(brightness=rng.uniform(1 - BRIGHTNESS, 1 + BRIGHTNESS),
                   contrast=rng.uniform(1 - CONTRAST, 1 + CONTRAST),
                   saturation=rng.uniform(1 - SATURATION, 1 + SATURATION), hue=rng.uniform(-HUE, HUE))
    if flip and do_flip:
        images, semantics, K = flip_snippet(images, semantics, K)
    inputs = color_jitter(images, **factors) if jitter and do_jitter else images
    return {"images": images, "inputs": inputs, "semantics": semantics, "K": K}
