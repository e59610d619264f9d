"""The two networks of a run as one value: their graphs, their configs, jitted inference.

``Model`` is the static half (NNX graph definitions and the networks' configs); the
parameters are a separate pytree (``{"depth": ..., "pose": ...}``), so the same model
serves the training step, inference and a checkpoint restored from disk. Its jitted
inference functions are built on first use and stored on the model itself, so they live
exactly as long as it does (nothing global keeps a model alive).
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, Callable

import jax
import jax.numpy as jnp
from flax import nnx
from jax.typing import ArrayLike

from sdjax.models.depth_net import DepthNet, DepthNetConfig
from sdjax.models.pose_net import PoseNet, PoseNetConfig, poses_to_T_src_tgt


@dataclasses.dataclass(frozen=True, eq=False)
class Model:
    """The static half of the networks (NNX graph definitions) and their configs.

    Attributes:
      depth_graph, pose_graph: ``nnx.split`` graph definitions of the two networks.
      depth_config, pose_config: the configs they were built from.
    """

    depth_graph: Any
    pose_graph: Any
    depth_config: DepthNetConfig
    pose_config: PoseNetConfig

    def depth_net(self, params) -> DepthNet:
        return nnx.merge(self.depth_graph, params["depth"])

    def pose_net(self, params) -> PoseNet:
        return nnx.merge(self.pose_graph, params["pose"])

    @functools.cached_property
    def jitted_depth(self) -> Callable[..., jax.Array]:
        """``(params, images [N,H,W,3], semantics [N,H,W]) -> depth [N,H,W]``, jitted."""
        return jax.jit(lambda params, images, semantics: 1.0 / predict_disparities(self, params, images, semantics)[0])

    @functools.cached_property
    def jitted_pose(self) -> Callable[..., jax.Array]:
        """``(params, stacks [N,3,H,W,3]) -> T_src_tgt [N,2,4,4]`` (``T_0_1``, ``T_2_1``), jitted."""
        return jax.jit(lambda params, stacks: predict_poses(self, params, stacks))


@functools.lru_cache(maxsize=32)
def _initializer(depth: DepthNetConfig, pose: PoseNetConfig, conv_impl: str):
    """The networks' graphs and their initializers compiled as one program ``key -> params``,
    once per process for each architecture: the seed is an argument, so every seed shares
    it (``nnx.Rngs(key)`` draws what ``nnx.Rngs(seed)`` does)."""
    graphs = {}

    def build(key):
        rngs = nnx.Rngs(key)
        params = {}
        for name, net in (("depth", DepthNet(depth, conv_impl=conv_impl, rngs=rngs)), ("pose", PoseNet(pose, rngs=rngs))):
            graphs[name], params[name] = nnx.split(net, nnx.Param)
        return params

    # One program for every initializer, not one compilation per layer as eagerly; on CPU
    # without XLA's backend optimisations, which cost far more to compile than a program
    # run once saves (values within an ulp; docs/measurements.md, "Building the networks").
    options = {"xla_backend_optimization_level": 0} if jax.default_backend() == "cpu" else None
    # On this process's first device, as eager initialisation places them (in a
    # multi-process run, jax.devices()[0] may belong to another process).
    here = jax.sharding.SingleDeviceSharding(jax.local_devices()[0])
    compiled = jax.jit(build, out_shardings=here).lower(jax.random.key(0)).compile(compiler_options=options)
    return graphs, compiled


def init_model(depth: DepthNetConfig = DepthNetConfig(), pose: PoseNetConfig = PoseNetConfig(), *, seed: int = 0,
               conv_impl: str = "auto") -> tuple[Model, dict]:
    """Builds both networks, seeded by ``seed``; returns the model and its parameters.

    ``conv_impl`` is ``DepthNet``'s: how the convolutions run, not what they compute (the
    parameters are the same under every choice).
    """
    graphs, initialize = _initializer(depth, pose, conv_impl)
    params = initialize(jax.random.key(seed))
    return Model(graphs["depth"], graphs["pose"], depth, pose), params


def predict_disparities(model: Model, params, images: ArrayLike, semantics: ArrayLike | None) -> list[jax.Array]:
    """The depth network on ``[N, H, W, 3]`` images with ``[N, H, W]`` integer labels
    (one-hot encoded here; ignored by the RGB-only network): 4 disparity maps
    ``[N, H / 2^s, W / 2^s]``, finest first."""
    images = jnp.asarray(images)
    onehot = None
    if model.depth_config.semantic_encoder:
        onehot = jax.nn.one_hot(semantics, model.depth_config.num_classes, dtype=images.dtype)
    return model.depth_net(params)(images, onehot)


def stack_frames(frames: ArrayLike) -> jax.Array:
    """``[B, F, H, W, C]`` frames -> ``[B, H, W, F * C]``: the pose network's input (SfMLearner's
    channel stacking, frame-major)."""
    frames = jnp.asarray(frames)
    B, F, H, W, C = frames.shape
    return jnp.transpose(frames, (0, 2, 3, 1, 4)).reshape(B, H, W, F * C)


def predict_poses(model: Model, params, stacks: ArrayLike) -> jax.Array:
    """``[B, 3, H, W, 3]`` snippets -> ``[B, 2, 4, 4]`` target-to-source transforms
    ``T_src_tgt`` of the two sources (``T_0_1``, ``T_2_1``)."""
    return poses_to_T_src_tgt(model.pose_net(params)(stack_frames(stacks)))
