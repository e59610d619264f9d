"""sdjax.models.export and the accelerator programs, checked on the CPU.

No GPU or TPU runs here; ``jax.export`` lowers for a platform without its device. The
paper's training step and both inference functions are lowered for CUDA and TPU with
``"auto"`` resolved for that platform, and must carry none of sdjax's CPU-only kernels
and have the CPU program's shapes and dtypes. The exported inference files are loaded in
a process that has never imported sdjax."""

import re
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax.config import load_config, override
from sdjax.errors import ArgumentError
from sdjax.losses import native
from sdjax.models import export as E
from sdjax.models import PoseNetConfig, init_model, onednn
from sdjax.models.layers import resolve_impl
from sdjax.train import create, make_optimizer, make_train_step
from tests.models.nets import TINY_DEPTH, TINY_POSE

H, W, B = 48, 160, 2
ACCELERATORS = ("cuda", "tpu")
#: The paper's config (kitti_eigen: both encoders at full width, every loss, Adam 2e-4)
#: at a small size.
PAPER = ["height=64", "width=208", "batch_size=2"]


def _targets(text: str) -> set[str]:
    return set(re.findall(r"custom_call @([\w.$-]+)", text))


def _avals(tree) -> list[tuple]:
    return [(tuple(x.shape), jnp.dtype(x.dtype)) for x in jax.tree.leaves(tree)]


@pytest.fixture(scope="module")
def portable():
    """TINY's networks with the convolutions an exported CPU program may carry."""
    return init_model(TINY_DEPTH, TINY_POSE, conv_impl=E.portable_impl(["cpu"]))


def test_auto_resolves_for_the_platform_a_program_is_lowered_for():
    for platform in ACCELERATORS:
        assert resolve_impl("auto", platform=platform) == "xla"
        assert native.resolve("auto", platform=platform) == "xla"
        with pytest.raises(onednn.OneDNNUnavailable, match=f"CPU backend only, this program's is '{platform}' "
                                                           r"\(this process's: 'cpu'\)"):
            resolve_impl("onednn", platform=platform)
        with pytest.raises(native.NativeUnavailable, match=f"this program's is '{platform}'"):
            native.resolve("native", platform=platform)
    assert resolve_impl("auto", platform="cpu") == resolve_impl("auto")
    assert E.portable_impl(["cpu"]) == "fast" and E.portable_impl(["cpu", "cuda"]) == "xla"


def test_the_paper_train_step_lowers_for_accelerators_without_cpu_kernels():
    cpu_config = load_config("kitti_eigen", PAPER)
    model, state = create(cpu_config)
    spec = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), state)
    b, h, w = cpu_config.batch_size, cpu_config.height, cpu_config.width
    batch = {"images": jax.ShapeDtypeStruct((b, 3, h, w, 3), jnp.float32),
             "semantics": jax.ShapeDtypeStruct((b, 3, h, w), jnp.int32),
             "K": jax.ShapeDtypeStruct((b, 3, 3), jnp.float32)}
    step = make_train_step(model, cpu_config.loss, make_optimizer(cpu_config), ss_impl=cpu_config.runtime.ss_impl)
    cpu = step.lower(spec, batch)
    if onednn.available() and native.available():  # this CPU's program does call them
        assert {"SdjaxConvForward", "SdjaxConvWeightGrad", "SdjaxLabelDistance"} <= _targets(cpu.as_text())
    steps = {}
    for platform in ACCELERATORS:
        kernels = (resolve_impl("auto", platform=platform), native.resolve("auto", platform=platform))
        if kernels not in steps:  # the same parameters: the kernels change, not the networks
            config = override(cpu_config, [f"runtime.conv_impl={kernels[0]}", f"runtime.ss_impl={kernels[1]}"])
            model, _ = create(config)
            steps[kernels] = make_train_step(model, config.loss, make_optimizer(config), ss_impl=kernels[1])
        step = steps[kernels]
        exported = jax.export.export(step, platforms=(platform,))(spec, batch)
        assert not E.sdjax_targets(exported), E.custom_call_targets(exported)
        assert _avals(exported.out_avals) == _avals(cpu.out_info)
        assert exported.platforms == (platform,)


def test_inference_exports_for_every_platform_and_matches_the_model(portable, tmp_path):
    model, params = portable
    rng = np.random.default_rng(0)
    images = rng.random((B, H, W, 3), np.float32)
    semantics = rng.integers(0, 19, (B, H, W)).astype(np.int32)
    snippets = rng.random((B, 3, H, W, 3), np.float32)
    depth = E.export_depth(model, params, height=H, width=W, batch=B)
    pose = E.export_pose(model, params, height=H, width=W, batch=B)
    np.testing.assert_allclose(depth.call(images, semantics), model.jitted_depth(params, images, semantics), rtol=1e-6)
    np.testing.assert_allclose(pose.call(snippets), model.jitted_pose(params, snippets), rtol=1e-6, atol=1e-7)
    # For accelerators: the XLA convolutions, the same parameters, the CPU export's shapes.
    xla_model, xla_params = init_model(TINY_DEPTH, TINY_POSE, conv_impl=E.portable_impl(ACCELERATORS))
    for p in ACCELERATORS + (("cpu",) + ACCELERATORS,):
        platforms = p if isinstance(p, tuple) else (p,)
        for fn, cpu in ((E.export_depth, depth), (E.export_pose, pose)):
            exported = fn(xla_model, xla_params, height=H, width=W, batch=B, platforms=platforms)
            assert exported.platforms == platforms and not E.sdjax_targets(exported)
            assert _avals(exported.in_avals) == _avals(cpu.in_avals)
            assert _avals(exported.out_avals) == _avals(cpu.out_avals)

    # Serialized, and called in a process that never imports sdjax.
    (tmp_path / "depth.bin").write_bytes(depth.serialize())
    np.save(tmp_path / "images.npy", images)
    np.save(tmp_path / "semantics.npy", semantics)
    code = ("import sys, jax, numpy as np; d = sys.argv[1]; "
            "f = jax.export.deserialize(open(d + '/depth.bin', 'rb').read()); "
            "np.save(d + '/out.npy', f.call(np.load(d + '/images.npy'), np.load(d + '/semantics.npy'))); "
            "assert not [m for m in sys.modules if m.startswith('sdjax')]")
    run = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr[-2000:]
    np.testing.assert_allclose(np.load(tmp_path / "out.npy"), depth.call(images, semantics), rtol=1e-6)


@pytest.mark.skipif(not onednn.available(), reason="oneDNN's extension does not load here")
def test_a_model_with_cpu_kernels_is_refused_naming_them():
    model, params = init_model(TINY_DEPTH, TINY_POSE, conv_impl="onednn")
    with pytest.raises(ArgumentError, match=r"`model`: the depth network calls sdjax's CPU-only kernels "
                                            r"\['SdjaxConvForward', 'SdjaxConvInputGrad'\]"):
        E.export_depth(model, params, height=H, width=W, batch=B)


@pytest.mark.parametrize("kwargs, message", [
    ({"platforms": ["gpu"]}, "platforms=['gpu']: expected distinct names of ('cpu', 'cuda', 'rocm', 'tpu')"),
    ({"platforms": []}, "platforms=[]: expected distinct names"),
    ({"platforms": ["cpu", "cpu"]}, "platforms=['cpu', 'cpu']: expected distinct names"),
    ({"height": 0}, "height=0: expected a positive integer, got 0"),
    ({"batch": 1.5}, "batch=1.5: expected a positive integer, got 1.5"),
])
def test_bad_arguments_are_named(portable, kwargs, message):
    model, params = portable
    args = {"height": H, "width": W, "batch": B, **kwargs}
    with pytest.raises(ArgumentError, match=re.escape(message)):
        E.export_pose(model, params, **args)


def test_onnx_files_run_in_onnxruntime_as_the_model_does():
    ort = pytest.importorskip("onnxruntime")
    pytest.importorskip("jax2onnx")
    # A pose head that is not zero at the start, so that the poses are not the identity.
    model, params = init_model(TINY_DEPTH, PoseNetConfig(width=0.125, zero_init=False), conv_impl="xla")
    rng = np.random.default_rng(2)
    images = rng.random((B, H, W, 3), np.float32)
    semantics = rng.integers(0, 19, (B, H, W)).astype(np.int32)
    snippets = rng.random((B, 3, H, W, 3), np.float32)
    depth = ort.InferenceSession(E.onnx_depth(model, params, height=H, width=W, batch=B))
    pose = ort.InferenceSession(E.onnx_pose(model, params, height=H, width=W, batch=B))
    assert [i.name for i in depth.get_inputs()] == ["images", "semantics"] and depth.get_outputs()[0].name == "depth"
    (d,) = depth.run(None, {"images": images, "semantics": semantics})
    (T,) = pose.run(None, {"snippets": snippets})
    # Measured: depth within 1e-5 relative (ONNX Runtime's own convolutions and sums).
    np.testing.assert_allclose(d, model.jitted_depth(params, images, semantics), rtol=1e-4)
    want = np.asarray(model.jitted_pose(params, snippets))
    assert np.abs(want[..., :3, 3]).max() > 1e-3  # the poses move
    np.testing.assert_allclose(T, want, rtol=1e-4, atol=1e-6)


def test_what_onnx_cannot_express_is_named():
    pytest.importorskip("jax2onnx")
    shrink = lambda x: jax.image.resize(x, (1, 2, 2, 1), method="linear")  # noqa: E731 antialiased: no ONNX op
    with pytest.raises(ArgumentError, match=r"format=onnx: jax2onnx cannot translate the shrink network: .*antialias"):
        E.to_onnx_bytes(shrink, [jax.ShapeDtypeStruct((1, 4, 4, 1), jnp.float32)], name="shrink", input_names=["x"],
                        output_names=["y"])
