r"""Photometric terms: SSIM, the reconstruction error ``re``, the auto-mask, and ``L_img``.

Paper, Sec. 3.1-3.2: Eqs. (2) ``re``, (4) the auto-mask :math:`\mu`, (5) the minimum
reprojection loss ``L_p`` and (8) its semantic version ``L_img`` with
``mre = re + b M_{t'}``.

Per-example kernels: no batch axis; sources stacked on a leading axis ``S`` (the paper's
``t' in {t-1, t+1}``, so ``S = 2``). Every loss returns ``(value, maps)``: the scalar and
a dict of per-pixel maps, whose ``"loss"`` entry is the per-pixel contribution (``value``
is its mean).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
from jax import lax
from jax.typing import ArrayLike

from sdjax._checks import Contract

__all__ = ["auto_mask", "image_loss", "reprojection_error", "ssim_dissimilarity"]

#: What an auto-masked pixel contributes to ``L_img`` (see ``image_loss``).
AUTOMASK_FILLS = ("identity", "zero")

SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2


def box3(x: ArrayLike) -> jax.Array:
    """3x3 mean filter with reflection padding (PyTorch ``ReflectionPad2d(1)``) over the
    last two axes of ``[..., h, w]``."""
    p = jnp.pad(x, ((0, 0),) * (x.ndim - 2) + ((1, 1), (1, 1)), mode="reflect")
    h, w = x.shape[-2:]
    # Separable (rows, then columns): half the work of nine shifted sums.
    rows = p[..., 0:h, :] + p[..., 1 : h + 1, :] + p[..., 2 : h + 2, :]
    return (rows[..., 0:w] + rows[..., 1 : w + 1] + rows[..., 2 : w + 2]) / 9.0


def _box3_adjoint(r):
    """The adjoint (transpose) of ``box3``: each value spread back over the 3x3 window
    it was averaged into, the reflected border rows and columns folded back onto the
    pixels they copy."""

    def along(r, axis):
        n, sl = r.shape[axis], functools.partial(lax.slice_in_dim, axis=axis)
        z = jnp.pad(r, [(2, 2) if a == axis % r.ndim else (0, 0) for a in range(r.ndim)])
        q = sl(z, 0, n + 2) + sl(z, 1, n + 3) + sl(z, 2, n + 4)  # the padded signal's cotangent
        at = (slice(None),) * (axis % r.ndim)
        return sl(q, 1, n + 1).at[at + (1,)].add(sl(q, 0, 1).squeeze(axis)).at[at + (n - 2,)].add(
            sl(q, n + 1, n + 2).squeeze(axis))

    return along(along(r, -2), -1) / 9.0


def _ssim_parts(x, y):
    mu_x, mu_y = box3(x), box3(y)
    a1 = 2 * mu_x * mu_y + SSIM_C1
    a2 = 2 * (box3(x * y) - mu_x * mu_y) + SSIM_C2
    b1 = mu_x**2 + mu_y**2 + SSIM_C1
    b2 = (box3(x * x) - mu_x**2) + (box3(y * y) - mu_y**2) + SSIM_C2
    return mu_x, mu_y, a1, a2, b1, b2


@jax.custom_vjp
def _ssim(x, y):
    """Per-pixel, per-channel SSIM of ``[C, h, w]`` (channels first) images (Wang et al.
    2004, 3x3 box window): ``(2 mu_x mu_y + C1)(2 sigma_xy + C2) / ((mu_x^2 + mu_y^2 +
    C1)(sigma_x^2 + sigma_y^2 + C2))``.

    Channels first because XLA:CPU vectorises these filters along the minor axis, which
    then holds a row of pixels rather than 3 channels. The VJP is written out (the chain
    rule through the five box-filtered moments, then one adjoint box filter on the four
    cotangent maps stacked): autodiff of the same formula gives the same numbers
    (``tests/losses/test_photometric.py``) but XLA:CPU ran it several times slower than the
    forward pass (docs/measurements.md, "SSIM")."""
    return _ssim_fwd(x, y)[0]


def _ssim_fwd(x, y):
    mu_x, mu_y, a1, a2, b1, b2 = _ssim_parts(x, y)
    return a1 * a2 / (b1 * b2), (x, y, mu_x, mu_y, a1, a2, b1, b2)


def _ssim_bwd(res, g):
    x, y, mu_x, mu_y, a1, a2, b1, b2 = res
    d = b1 * b2
    s = a1 * a2 / d
    # d S / d mu_x = mu_y common - mu_x spread (and x <-> y); box(x y), box(x^2), box(y^2)
    # enter through a2 and b2 only.
    common = 2 * (a2 - a1) / d
    spread = 2 * s * (1 / b1 - 1 / b2)
    g_mu_x = g * (mu_y * common - mu_x * spread)
    g_mu_y = g * (mu_x * common - mu_y * spread)
    g_xy = g * 2 * a1 / d
    g_sq = -g * s / b2
    t_mu_x, t_mu_y, t_xy, t_sq = _box3_adjoint(jnp.stack([g_mu_x, g_mu_y, g_xy, g_sq]))
    return t_mu_x + 2 * x * t_sq + y * t_xy, t_mu_y + 2 * y * t_sq + x * t_xy


_ssim.defvjp(_ssim_fwd, _ssim_bwd)


def ssim_dissimilarity(x: ArrayLike, y: ArrayLike) -> jax.Array:
    r"""Per-pixel ``clip((1 - SSIM(x, y)) / 2, 0, 1)``, averaged over channels.

    The Monodepth2 convention: 3x3 box-filter statistics with reflection padding 1,
    ``C1 = 0.01^2``, ``C2 = 0.03^2``, for images in [0, 1]. Differentiable in both
    images by reverse mode (``jax.grad``, ``jax.vjp``: a hand-written VJP, see ``_ssim``);
    forward mode (``jax.jvp``, ``jax.jacfwd``) raises, as for any ``jax.custom_vjp``.

    Args:
      x, y: ``[h, w, C]`` images (``h, w >= 2``).

    Returns:
      ``[h, w]`` dissimilarity in [0, 1].
    """
    c = Contract("ssim_dissimilarity")
    x = c.floating("x", x, "h w C")
    y = c.floating("y", y, "h w C", like=x)
    x, y = jnp.moveaxis(x, -1, 0), jnp.moveaxis(y, -1, 0)
    return jnp.mean(jnp.clip((1 - _ssim(x, y)) / 2, 0, 1), axis=0)


def reprojection_error(target: ArrayLike, pred: ArrayLike, *, alpha: float = 0.85) -> jax.Array:
    r"""The paper's Eq. (2), ``re = (alpha / 2) (1 - SSIM) + (1 - alpha) |I_t - I_hat|``.

    ``(1 - SSIM) / 2`` is clipped to [0, 1] and the L1 term is the *mean* over channels, as
    in Monodepth2 (the paper writes a 1-norm, a sum over channels; the mean keeps
    ``re <= 1`` for images in [0, 1], which the constant ``b`` of ``L_img`` relies on).

    Args:
      target: ``[h, w, C]`` target image ``I_t``.
      pred: ``[h, w, C]`` reconstruction ``I_hat_{t' -> t}`` (or an unwarped source).
      alpha: SSIM weight.

    Returns:
      ``[h, w]`` per-pixel error in [0, 1].
    """
    c = Contract("reprojection_error")
    target = c.floating("target", target, "h w C")
    pred = c.floating("pred", pred, "h w C", like=target)
    l1 = jnp.mean(jnp.abs(target - pred), axis=-1)
    return alpha * ssim_dissimilarity(target, pred) + (1 - alpha) * l1


def auto_mask(min_error: ArrayLike, min_identity_error: ArrayLike, *, noise: ArrayLike | None = None) -> jax.Array:
    r"""Monodepth2's auto-mask, the Iverson bracket of the paper's Eqs. (4) and (9).

    ``mu = [min_t' (m)re(I_t, I_hat_{t'->t}) < min_t' re(I_t, I_{t'})]``: keep a pixel only
    where warping explains it better than not moving at all (static camera, objects
    moving with the camera, textureless regions drop out).

    Monodepth2 breaks ties (a camera that did not move warps to the identity exactly) by
    adding ``1e-5 N(0, 1)`` to each source's identity error. Here one noise map is added
    to the *minimum* identity error, so the mask is the same whichever order the sources
    come in.

    Args:
      min_error: ``[h, w]`` minimum over sources of the warped error.
      min_identity_error: ``[h, w]`` minimum over sources of the un-warped error.
      noise: optional ``[h, w]`` tie-break added to ``min_identity_error``.

    Returns:
      ``[h, w]`` bool mask, True where the pixel is kept.
    """
    c = Contract("auto_mask")
    min_error = c.floating("min_error", min_error, "h w")
    min_identity_error = c.floating("min_identity_error", min_identity_error, "h w", like=min_error)
    if noise is not None:
        min_identity_error = min_identity_error + c.floating("noise", noise, "h w", like=min_error)
    return min_error < min_identity_error


def image_loss(target: ArrayLike, warped: ArrayLike, sources: ArrayLike, mismatch: ArrayLike, *, alpha: float = 0.85,
               b: float = 2.0, automask: bool = True, automask_fill: str = 'identity',
               automask_weight: ArrayLike | None = None, key: jax.Array | None = None, noise_scale: float = 1e-05,
               identity_error: ArrayLike | None = None) -> tuple[jax.Array, dict[str, jax.Array]]:
    r"""``L_img``, the paper's Eq. (9): auto-masked minimum of ``mre = re + b M_{t'}``.

    .. math::
       L_{img} = \sum_{u,v} \Big[\min_{t'} mre(I_t, \hat I_{t'\to t}) < \min_{t'} re(I_t, I_{t'})\Big]
                 \min_{t'} mre(I_t, \hat I_{t'\to t})

    ``b`` must exceed every ``re``; since ``re <= 1`` (see ``reprojection_error``), the
    default ``b = 2`` does. A pixel whose sources are all masked then has ``min mre > 1``,
    loses to the identity error and drops out; a pixel masked in one source only takes the
    other. The paper sums over pixels; here the sum is divided by the pixel count (a
    constant factor, so the weights keep their meaning across resolutions). With
    ``mismatch = 0`` this is Monodepth2's ``L_p`` (Eq. 5).

    What a masked pixel contributes (``automask_fill``). As written, the bracket zeroes
    it (``"zero"``): then a mean over all pixels is lowered by any error that masks more
    pixels, and from the zero-motion start a *sideways* translation, which explains few
    pixels better than standing still, scores lower than the true forward motion (a
    32x96, 250-step run ended 95 deg off the true direction). Monodepth2's code instead
    takes the per-pixel minimum of the warped and the identity error (``"identity"``,
    the default): a masked pixel costs its identity error (no gradient, as the bracket),
    the kept pixels are the same, and the value is continuous in the prediction with its
    minimum at the true motion.

    Args:
      target: ``[h, w, 3]`` target image.
      warped: ``[S, h, w, 3]`` sources warped into the target.
      sources: ``[S, h, w, 3]`` the source images, un-warped (for the auto-mask).
      mismatch: ``[S, h, w]`` the semantic mismatch mask ``M_{t'}`` (1 = exclude).
      alpha: SSIM weight of ``re``.
      b: the paper's constant ``b``.
      automask: apply the auto-mask bracket (False: plain minimum reprojection).
      automask_fill: "identity" or "zero", see above.
      automask_weight: optional scalar in [0, 1] (may be traced) blending the auto-masked
        loss (1) with the plain minimum reprojection (0): the objective's warm-up.
      key: PRNG key for the auto-mask tie-break noise (None: no noise).
      noise_scale: standard deviation of that noise.
      identity_error: ``[S, h, w]`` ``re(target, sources)`` if already computed (it does
        not depend on the prediction: the objective computes it once for all scales).

    Returns:
      ``(value, maps)`` with maps ``loss``, ``re`` ``[S, h, w]``, ``re_identity``
      ``[S, h, w]``, ``min_mre``, ``automask`` (float 0/1), ``selected_source`` (int).
    """
    c = Contract("image_loss")
    if automask_fill not in AUTOMASK_FILLS:
        raise ValueError(f"image_loss: argument `automask_fill` must be one of {AUTOMASK_FILLS}, got {automask_fill!r}")
    target = c.floating("target", target, "h w C")
    warped = c.floating("warped", warped, "S h w C", like=target)
    sources = c.floating("sources", sources, "S h w C", like=target)
    mismatch = c.shape("mismatch", mismatch, "S h w").astype(target.dtype)
    re = jax.vmap(lambda p: reprojection_error(target, p, alpha=alpha))(warped)
    mre = re + b * mismatch
    min_mre = jnp.min(mre, axis=0)
    if automask:
        if identity_error is None:
            re_identity = jax.vmap(lambda p: reprojection_error(target, p, alpha=alpha))(sources)
        else:
            re_identity = c.floating("identity_error", identity_error, "S h w", like=target)
        noise = None if key is None else noise_scale * jax.random.normal(key, min_mre.shape, min_mre.dtype)
        mu = auto_mask(min_mre, jnp.min(re_identity, axis=0), noise=noise).astype(target.dtype)
        # Masked pixels: the identity error (a constant of the prediction) or nothing.
        fill = (1 - mu) * jnp.min(re_identity, axis=0) if automask_fill == "identity" else 0.0
        if automask_weight is not None:
            w = jnp.asarray(automask_weight, target.dtype)
            mu, fill = w * mu + (1 - w) * (min_mre < b).astype(target.dtype), w * fill
    else:
        re_identity = jnp.zeros_like(re)
        # Without the auto-mask a pixel masked in every source is still dropped (its
        # mre exceeds b), so the constant b never enters the loss.
        mu = (min_mre < b).astype(target.dtype)
        fill = 0.0
    loss_map = mu * min_mre + fill
    maps = {
        "loss": loss_map,
        "re": re,
        "re_identity": re_identity,
        "min_mre": min_mre,
        "automask": mu,
        "selected_source": jnp.argmin(mre, axis=0),
    }
    return jnp.mean(loss_map), maps
