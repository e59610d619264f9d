"""Monodepth2's augmentation of a snippet: horizontal flip (with K) and colour jitter; and
sdjax's turn: the snippet as seen by a camera that also yaws at a constant rate."""

from __future__ import annotations

import cv2
import numpy as np

from sdjax.data.synthetic.world import yaw_matrix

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


def turn_snippet(images: np.ndarray, semantics: np.ndarray, K: np.ndarray, degrees_per_frame: float):
    """The snippet seen by a camera that turns ``degrees_per_frame`` more per frame about its
    own centre: ``images [F, H, W, 3]``, ``semantics [F, H, W]``, K ``[3, 3]``.

    Frame ``k`` (the target is the middle one, ``c = F // 2``) is re-imaged by a camera turned
    right by ``degrees_per_frame * (k - c)``. A rotation about the centre moves pixels by the
    homography ``K R K^-1`` whatever the depth, so the result is the video of the same scene
    and the same translations with the relative rotations changed exactly: the pose that
    explains source ``k`` is ``R_k @ T_src_tgt`` with ``R_k`` the turn's rotation,
    ``yaw_matrix(-radians(degrees_per_frame * (k - c)))`` in the world's heading convention
    (returned as ``[F, 3, 3]``). Images are resampled bilinearly, labels by nearest
    neighbour, the border replicated (as ``sdjax.sampling``); the target frame is returned
    unchanged.

    Not in the paper or its bases (sdjax's option ``data.turn_degrees``): the synthetic drives
    turn less and less often than the held-out KITTI ones, and a pose net trained on a few of
    them under-turns (docs/world.md); this gives it every yaw rate up to the option's.
    """
    F, H, W = semantics.shape
    c = F // 2
    K64 = np.asarray(K, np.float64)
    out_images, out_labels, rotations = images.copy(), semantics.copy(), []
    for k in range(F):
        R = yaw_matrix(-np.radians(degrees_per_frame * (k - c)))
        rotations.append(R)
        if k == c:
            continue
        homography = K64 @ R @ np.linalg.inv(K64)
        out_images[k] = cv2.warpPerspective(images[k], homography, (W, H), flags=cv2.INTER_LINEAR,
                                            borderMode=cv2.BORDER_REPLICATE)
        # float32 carries every label exactly (OpenCV does not warp int32 maps).
        out_labels[k] = cv2.warpPerspective(semantics[k].astype(np.float32), homography, (W, H),
                                            flags=cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE)
    return out_images, out_labels, np.stack(rotations)


def augment(images, semantics, K, rng: np.random.Generator, *, flip: bool, jitter: bool,
            turn_degrees: float = 0.0) -> dict:
    """Monodepth2's augmentation of one snippet: each with probability 1/2, a horizontal flip
    (images, semantics, K) and a colour jitter of the network inputs only; with
    ``turn_degrees > 0``, also with probability 1/2, a turn (``turn_snippet``) at a yaw rate
    drawn uniformly from ``[-turn_degrees, turn_degrees]`` per frame, after the flip."""
    do_flip, do_jitter = rng.random() < 0.5, rng.random() < 0.5
    factors = dict(brightness=rng.uniform(1 - BRIGHTNESS, 1 + BRIGHTNESS),
                   contrast=rng.uniform(1 - CONTRAST, 1 + CONTRAST),
                   saturation=rng.uniform(1 - SATURATION, 1 + SATURATION), hue=rng.uniform(-HUE, HUE))
    if flip and do_flip:
        images, semantics, K = flip_snippet(images, semantics, K)
    # Drawn after the others, so that a run without the turn sees the batches it always did.
    if turn_degrees > 0 and rng.random() < 0.5:
        images, semantics, _ = turn_snippet(images, semantics, K, rng.uniform(-turn_degrees, turn_degrees))
    inputs = color_jitter(images, **factors) if jitter and do_jitter else images
    return {"images": images, "inputs": inputs, "semantics": semantics, "K": K}
