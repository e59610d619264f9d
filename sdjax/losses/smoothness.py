r"""Edge-aware smoothness ``L_smooth``, the paper's Eq. (6) (Sec. 3.1, after Godard et al. 2017)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.typing import ArrayLike

from sdjax._checks import Contract

__all__ = ["smoothness_loss"]


def smoothness_loss(disparity: ArrayLike, image: ArrayLike) -> jax.Array:
    r"""``L_smooth = sum |grad D| . exp(-|grad I|)`` on mean-normalised disparity.

    First-order differences along x and y; the image gradient is the mean over channels
    of the absolute difference. The disparity is divided by its mean first (Monodepth2),
    so the term does not shrink the depth scale. The value is
    ``mean(|dx D| e^{-|dx I|}) + mean(|dy D| e^{-|dy I|})`` (Monodepth2's form; the paper
    sums over pixels).

    Args:
      disparity: ``[h, w]`` disparity (inverse depth).
      image: ``[h, w, C]`` the image at the same resolution.

    Returns:
      ``(value, maps)``: maps ``loss`` ``[h, w]``, the x term on each pixel's left
      neighbour plus the y term on its upper one (last column / row zero-padded).
    """
    c = Contract("smoothness_loss")
    disparity = c.floating("disparity", disparity, "h w")
    image = c.floating("image", image, "h w C", like=disparity)
    d = disparity / (jnp.mean(disparity) + 1e-7)
    dx = jnp.abs(d[:, :-1] - d[:, 1:]) * jnp.exp(-jnp.mean(jnp.abs(image[:, :-1] - image[:, 1:]), -1))
    dy = jnp.abs(d[:-1] - d[1:]) * jnp.exp(-jnp.mean(jnp.abs(image[:-1] - image[1:]), -1))
    loss_map = jnp.pad(dx, ((0, 0), (0, 1))) + jnp.pad(dy, ((0, 1), (0, 0)))
    return jnp.mean(dx) + jnp.mean(dy), {"loss": loss_map}
