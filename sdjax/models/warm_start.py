"""Start a network from another run's weights (monodepth2's ``--load_weights_folder``).

``transfer(source, target, source_depth=..., target_depth=...)`` returns ``target``'s
parameter tree filled with ``source``'s weights, layer by layer, and what it did. Layers
must have the same shapes (the same widths and kernels; the image size may differ: the
networks are fully convolutional), with one exception, the semantic encoder:

* a dual-encoder checkpoint into an RGB-only network (a map-free run): the RGB encoder,
  the decoder and the pose net are taken; the semantic encoder is left out, and so are the
  decoder's input channels that carried its features (``depth_net.decoder_inputs`` says
  which rows of each kernel those are);
* an RGB-only checkpoint into a dual-encoder network: the semantic encoder keeps its fresh
  initialisation and the decoder's rows for its features start at zero, so the network
  starts out computing exactly what the checkpoint did; the semantic path then learns.

A shape that differs anywhere else is a ``ValueError`` naming the layer and both shapes.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from sdjax.models.depth_net import DepthNetConfig, decoder_inputs


def _name(path) -> str:
    """``"depth/iconvs/0/kernel"`` from a key path (``['depth']['iconvs'][0]['kernel'].value``)."""
    parts = []
    for k in path:
        if isinstance(k, jax.tree_util.DictKey):
            parts.append(str(k.key))
        elif isinstance(k, jax.tree_util.SequenceKey):
            parts.append(str(k.idx))
    return "/".join(parts)


def _remap_rows(kernel: np.ndarray, have, want, layer: str) -> np.ndarray:
    """``kernel [kh, kw, cin, cout]`` with its input rows laid out as ``have`` ->
    laid out as ``want`` (parts in ``want`` only are zero rows)."""
    offsets, start = {}, 0
    for part, n in have:
        offsets[part] = (start, n)
        start += n
    if start != kernel.shape[2]:
        raise ValueError(f"layer depth/{layer}: the checkpoint's kernel has {kernel.shape[2]} input channels, its "
                         f"config describes {start}")
    rows = []
    for part, n in want:
        if part not in offsets:
            rows.append(np.zeros(kernel.shape[:2] + (n,) + kernel.shape[3:], kernel.dtype))
            continue
        s, m = offsets[part]
        if m != n:
            raise ValueError(f"layer depth/{layer}: the checkpoint's `{part}` input has {m} channels, this run's "
                             f"{n} (another network width?)")
        rows.append(kernel[:, :, s:s + n])
    return np.concatenate(rows, axis=2)


def transfer(source, target, *, source_depth: DepthNetConfig,
             target_depth: DepthNetConfig) -> tuple[object, list[str]]:
    """``target`` (a ``{"depth": ..., "pose": ...}`` parameter tree) with ``source``'s
    weights; returns ``(params, notes)``, ``notes`` saying what was not taken one to one.

    See the module docstring for the semantic encoder; any other difference in shape or in
    the set of layers is a ``ValueError`` naming the layer.
    """
    src = {_name(p): np.asarray(v) for p, v in jax.tree_util.tree_flatten_with_path(source)[0]}
    have, want = decoder_inputs(source_depth), decoder_inputs(target_depth)
    taken, fresh, remapped = set(), [], []

    def take(path, t):
        name = _name(path)
        if name not in src:
            if name.startswith("depth/sem/"):
                fresh.append(name)
                return t
            raise ValueError(f"layer {name}: not in the checkpoint (another architecture?)")
        taken.add(name)
        s = src[name]
        layer = name.removeprefix("depth/").rsplit("/", 1)[0]
        if name.startswith("depth/") and name.endswith("/kernel") and layer in want and have[layer] != want[layer]:
            s = _remap_rows(s, have[layer], want[layer], layer)
            remapped.append(layer)
        if s.shape != t.shape:
            raise ValueError(f"layer {name}: the checkpoint has shape {s.shape}, this run needs {t.shape} "
                             "(another network width or kernel size?)")
        return jnp.asarray(s, t.dtype)

    params = jax.tree_util.tree_map_with_path(take, target)
    notes = []
    unused = sorted(n for n in src if n not in taken)
    if any(n.startswith("depth/sem/") for n in unused):
        notes.append("the checkpoint's semantic encoder is not used (this network has none); the decoder's input "
                     f"channels from it are dropped ({len(remapped)} layers): RGB encoder, decoder and pose net taken")
    elif fresh:
        notes.append("the checkpoint has no semantic encoder: this network's semantic encoder starts fresh, and the decoder's input "
                     f"channels from it start at zero ({len(remapped)} layers); RGB encoder, decoder and pose net taken")
    others = [n for n in unused if not n.startswith("depth/sem/")]
    if others:
        raise ValueError(f"layer {others[0]}: in the checkpoint but not in this network (another architecture?)")
    return params, notes
