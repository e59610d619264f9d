r"""The paper's depth network: DispNet with two parallel encoders (RGB and semantics).

Following SfMLearner's DispNet (Zhou et al. 2017), which the paper builds on: each encoder
is 7 stages of a stride-2 and a stride-1 convolution (14 convolutions, widths 32, 64, 128,
256, 512, 512, 512); the decoder has 7 transposed convolutions (stride 2) and 7
convolutions, with skip connections, and predicts disparity at 4 scales. Every
convolution is followed by ReLU, padding ``(k - 1) // 2`` as in SfMLearner's PyTorch port.

The paper (Sec. 3.4) puts two encoders side by side, one on the RGB image and one on the
19-channel one-hot semantic map; their deepest features are concatenated into the
decoder, and each skip connection takes both encoders' stage outputs.

Kernel sizes: the paper's text says the first four are "5, 5, 7, 7"; SfMLearner's
DispNet, which this network follows, uses 7, 7, 5, 5 (stage 1 at 7x7, stage 2 at 5x5).
``DepthNetConfig.first_kernels`` holds them and defaults to SfMLearner's 7, 7, 5, 5.

Each upsampled map is cropped to its skip connection's shape, as SfMLearner's
``crop_like`` does, so any input size works (128x416 is not a multiple of 128).
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
from flax import nnx

from sdjax import semantics as sem
from sdjax.models.layers import IMPLS, Conv, ConvTranspose

ENCODER_WIDTHS = (32, 64, 128, 256, 512, 512, 512)
DECODER_WIDTHS = (512, 512, 256, 128, 64, 32, 16)
#: The smallest image side the network accepts (each side is halved seven times).
MIN_SIZE = 32


@dataclasses.dataclass(frozen=True)
class DepthNetConfig:
    """Architecture of the depth network."""

    # Two encoders (RGB + one-hot semantics, the paper) or one (RGB only, SfMLearner's
    # DispNetS, for baselines).
    semantic_encoder: bool = True
    # Channel multiplier for every layer (1.0 = the paper's widths; CPU runs use less).
    width: float = 1.0
    # Kernel sizes of the first four encoder convolutions (SfMLearner: 7, 7, 5, 5; the
    # paper's text: 5, 5, 7, 7); all later ones are 3.
    first_kernels: tuple[int, int, int, int] = (7, 7, 5, 5)
    # Number of semantic classes (channels of the semantic encoder's input).
    num_classes: int = sem.NUM_CLASSES
    # Disparity from the sigmoid: "sfmlearner" (alpha * sigmoid + beta) or "monodepth2"
    # (1 / max_depth + (1 / min_depth - 1 / max_depth) * sigmoid).
    disp_mapping: str = "sfmlearner"
    # SfMLearner's alpha, beta (disparity in [0.01, 10.01], depth in [0.1, 100] m).
    alpha: float = 10.0
    beta: float = 0.01
    # Monodepth2's depth range.
    min_depth: float = 0.1
    max_depth: float = 100.0
    # Depth the untrained network predicts (metres; the bias of the disparity heads), or
    # 0 for a zero bias (SfMLearner, Monodepth2: about 0.2 m, two octaves from the 0.1 m
    # floor). 10 m is a typical street depth: with a pose net that outputs metres per
    # frame the scale starts near the truth.
    init_depth: float = 10.0

    def __post_init__(self):
        if not (self.width > 0 and math.isfinite(self.width)):
            raise ValueError(f"DepthNetConfig.width: must be positive and finite, got {self.width}")
        for name in ("alpha", "beta", "min_depth", "max_depth", "init_depth"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"DepthNetConfig.{name}: must be a finite number, got {getattr(self, name)}")
        if len(self.first_kernels) != 4 or any(k < 1 or k % 2 == 0 for k in self.first_kernels):
            raise ValueError(f"DepthNetConfig.first_kernels: expected four odd sizes, got {self.first_kernels}")
        if self.disp_mapping not in ("sfmlearner", "monodepth2"):
            raise ValueError(f"DepthNetConfig.disp_mapping: expected 'sfmlearner' or 'monodepth2', got {self.disp_mapping!r}")
        if not 0 < self.min_depth < self.max_depth:
            raise ValueError(f"DepthNetConfig: need 0 < min_depth < max_depth, got {self.min_depth}, {self.max_depth}")
        lo, hi = self.depth_range()
        if self.init_depth != 0 and not lo < self.init_depth < hi:
            raise ValueError(f"DepthNetConfig.init_depth: must lie inside the depth range ({lo:.3g}, {hi:.3g}) or be 0, "
                             f"got {self.init_depth}")

    def depth_range(self) -> tuple[float, float]:
        """The nearest and farthest depth the disparity mapping can output."""
        if self.disp_mapping == "sfmlearner":
            return 1.0 / (self.alpha + self.beta), 1.0 / self.beta
        return self.min_depth, self.max_depth

    def kernels(self) -> tuple[int, ...]:
        return tuple(self.first_kernels) + (3,) * 10

    def channels(self, widths) -> tuple[int, ...]:
        return tuple(max(1, int(round(w * self.width))) for w in widths)


def _conv(cin, cout, k, stride, rngs, impl="auto"):
    p = (k - 1) // 2
    return Conv(cin, cout, (k, k), strides=(stride, stride), padding=((p, p), (p, p)), impl=impl, rngs=rngs)


class Encoder(nnx.Module):
    """7 stages of (stride-2 conv, stride-1 conv), ReLU after each; returns every stage."""

    def __init__(self, cin: int, config: DepthNetConfig, *, conv_impl: str, rngs: nnx.Rngs):
        ks, widths = config.kernels(), config.channels(ENCODER_WIDTHS)
        layers, prev = [], cin
        for i, c in enumerate(widths):
            layers += [_conv(prev, c, ks[2 * i], 2, rngs, conv_impl),
                       _conv(c, c, ks[2 * i + 1], 1, rngs, conv_impl)]
            prev = c
        self.layers = nnx.List(layers)

    def __call__(self, x):
        stages = []
        for i in range(0, len(self.layers), 2):
            x = jax.nn.relu(self.layers[i + 1](jax.nn.relu(self.layers[i](x))))
            stages.append(x)
        return stages


def decoder_inputs(config: DepthNetConfig) -> dict[str, tuple[tuple[str, int], ...]]:
    """The parts of each decoder layer's input channels, in ``DepthNet.__call__``'s order:
    ``{"upconvs/0": (("rgb", c), ("sem", c)), "iconvs/4": (("up", c), ("rgb", c), ("sem", c),
    ("disp", 1)), ...}`` (``sem`` only with the semantic encoder). What a kernel's input
    rows mean, so weights can move between an RGB-only and a dual-encoder network
    (``sdjax.models.warm_start``)."""
    enc, dec = config.channels(ENCODER_WIDTHS), config.channels(DECODER_WIDTHS)
    encoders = ("rgb", "sem") if config.semantic_encoder else ("rgb",)
    parts = {"upconvs/0": tuple((e, enc[6]) for e in encoders)}
    for i, c in enumerate(dec):
        if i > 0:
            parts[f"upconvs/{i}"] = (("up", dec[i - 1]),)
        skip = tuple((e, enc[5 - i]) for e in encoders) if i < 6 else ()
        parts[f"iconvs/{i}"] = (("up", c),) + skip + ((("disp", 1),) if i >= 4 else ())
    return parts


def _crop(x, like):
    return x[:, : like.shape[1], : like.shape[2]]


def _up2(x, like):
    b, h, w, c = x.shape
    # antialias only acts when shrinking, so off changes nothing here (bit-equal) and keeps
    # the op within what ONNX converters translate.
    return _crop(jax.image.resize(x, (b, 2 * h, 2 * w, c), method="linear", antialias=False), like)


class DepthNet(nnx.Module):
    """``DepthNet(config)(image, semantics)`` -> disparities at 4 scales, finest first.

    Args:
      config: the architecture (``DepthNetConfig``).
      conv_impl: how the convolutions are computed: "fast" (``sdjax.models.layers``:
        phase-decomposed transposed convolutions, GEMM weight gradients, for XLA:CPU),
        "onednn" (oneDNN's own CPU kernels through the XLA FFI: the ``onednn`` extra,
        ``sdjax.models.onednn``), "xla" (Flax's plain layers: cuDNN on GPU) or "auto"
        (onednn on one CPU device where it loads, else fast; xla elsewhere). The same
        function to float rounding, with the same parameters: how the network runs, not
        what it is.

    The call ``net(image, semantics)`` takes ``image``, ``[B, H, W, 3]`` RGB in [0, 1], and
    ``semantics``, ``[B, H, W, C]`` one-hot labels (ignored, and may be None, without the
    semantic encoder), and returns a list of 4 ``[B, h_s, w_s]`` disparities (scale ``s`` =
    1/2^s of the input).
    """

    def __init__(self, config: DepthNetConfig = DepthNetConfig(), *, conv_impl: str = "auto", rngs: nnx.Rngs):
        if conv_impl not in IMPLS:
            raise ValueError(f"DepthNet: conv_impl expected one of {IMPLS}, got {conv_impl!r}")
        self.config = config
        self.rgb = Encoder(3, config, conv_impl=conv_impl, rngs=rngs)
        self.sem = Encoder(config.num_classes, config, conv_impl=conv_impl, rngs=rngs) if config.semantic_encoder else None
        n_enc = 2 if config.semantic_encoder else 1
        enc, dec = config.channels(ENCODER_WIDTHS), config.channels(DECODER_WIDTHS)
        ups, iconvs, prev = [], [], enc[6] * n_enc
        for i, c in enumerate(dec):
            ups.append(ConvTranspose(prev, c, (3, 3), strides=(2, 2), padding="SAME", impl=conv_impl, rngs=rngs))
            skip = enc[5 - i] * n_enc if i < 6 else 0  # iconv1 has no encoder skip
            extra = 1 if i >= 4 else 0  # the upsampled coarser disparity (scales 3, 2, 1)
            iconvs.append(_conv(c + skip + extra, c, 3, 1, rngs, conv_impl))
            prev = c
        self.upconvs = nnx.List(ups)
        self.iconvs = nnx.List(iconvs)
        self.predict = nnx.List([_conv(c, 1, 3, 1, rngs, conv_impl) for c in dec[3:]])
        if config.init_depth:
            for head in self.predict:
                head.bias[...] = jnp.full_like(head.bias[...], self.disparity_to_logit(1.0 / config.init_depth))

    def disparity_to_logit(self, disparity: float) -> float:
        """The pre-sigmoid value that ``sigmoid_to_disparity`` maps to ``disparity``."""
        c = self.config
        if c.disp_mapping == "sfmlearner":
            p = (disparity - c.beta) / c.alpha
        else:
            lo, hi = 1.0 / c.max_depth, 1.0 / c.min_depth
            p = (disparity - lo) / (hi - lo)
        return math.log(p) - math.log1p(-p)

    def sigmoid_to_disparity(self, x):
        c = self.config
        if c.disp_mapping == "sfmlearner":
            return c.alpha * jax.nn.sigmoid(x) + c.beta
        lo, hi = 1.0 / c.max_depth, 1.0 / c.min_depth
        return lo + (hi - lo) * jax.nn.sigmoid(x)

    def __call__(self, image, semantics=None):
        if image.ndim != 4 or image.shape[-1] != 3:
            raise ValueError(f"DepthNet: argument `image` must have shape [B, H, W, 3], got shape {image.shape}")
        if min(image.shape[1:3]) < MIN_SIZE:
            raise ValueError(f"DepthNet: image sides must be at least {MIN_SIZE}, got {image.shape[1:3]}")
        skips = self.rgb(image)
        if self.sem is not None:
            if semantics is None or semantics.shape[:3] != image.shape[:3]:
                raise ValueError(
                    "DepthNet: the semantic encoder needs `semantics` of shape "
                    f"{image.shape[:3] + (self.config.num_classes,)}, got "
                    f"{None if semantics is None else semantics.shape}"
                )
            skips = [jnp.concatenate(p, axis=-1) for p in zip(skips, self.sem(semantics.astype(image.dtype)))]
        x, disps = skips[6], []
        for i in range(7):
            like = skips[5 - i] if i < 6 else image
            x = _crop(jax.nn.relu(self.upconvs[i](x)), like)
            parts = [x] + ([skips[5 - i]] if i < 6 else [])
            if i >= 4:
                parts.append(_up2(disps[-1][..., None], like))
            x = jax.nn.relu(self.iconvs[i](jnp.concatenate(parts, axis=-1)))
            if i >= 3:
                disps.append(self.sigmoid_to_disparity(self.predict[i - 3](x))[..., 0])
        return disps[::-1]


def count_params(module: nnx.Module) -> int:
    """The number of trainable parameters (``nnx.Param`` entries) of a network."""
    return sum(x.size for x in jax.tree.leaves(nnx.state(module, nnx.Param)))
