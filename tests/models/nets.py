"""Networks for the model tests, built as the library builds them."""

from flax import nnx

from sdjax.models import DepthNet, DepthNetConfig, PoseNetConfig, init_model

#: TINY's networks (tests/train/tiny.py): initialised by the program its training tests share.
TINY_DEPTH, TINY_POSE = DepthNetConfig(width=0.125), PoseNetConfig(width=0.125)


def depth_graphs(impl: str, *, against: str = "xla"):
    """TINY's depth network under ``impl`` (graph and parameters, initialised by
    ``init_model``: one jitted program, not one compilation per layer as eagerly) and the
    same network's graph under ``against`` (abstract: nothing initialised or compiled).

    Returns ``(graph, params, other_graph)``; the parameters fit both graphs."""
    model, params = init_model(TINY_DEPTH, TINY_POSE, conv_impl=impl)
    other = nnx.eval_shape(lambda: DepthNet(TINY_DEPTH, conv_impl=against, rngs=nnx.Rngs(0)))
    return model.depth_graph, params["depth"], nnx.split(other, nnx.Param)[0]
