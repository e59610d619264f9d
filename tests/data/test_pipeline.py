"""The input pipeline: every split frame loads, K, augmentation, flips, resume, bad files."""

import cv2
import jax.numpy as jnp
import numpy as np
import pytest

from sdjax.config import override
from sdjax import geometry as G
from sdjax.data import pipeline as P
from sdjax.data.kitti import DataError, KittiRaw, open_layout, read_split
from sdjax.data.synthetic.dataset import SyntheticDrive
from sdjax.data.synthetic.renderer import kitti_intrinsics
from tests.data.conftest import H, W

h, w = 48, 160  # the training resolution: a resize in both directions' scale


def _source(root, **kw):
    kw = dict(split=root / "splits" / "synthetic", height=h, width=w, workers=2) | kw
    return P.KittiSource(root, **kw)


@pytest.mark.float64
def test_every_frame_of_the_split_loads(kitti_export):
    root, _ = kitti_export
    src = _source(root, flip=False, jitter=False)
    lines = read_split(root / "splits" / "synthetic")
    assert [l.where for l in src.lines] == [l.where for l in lines] and not src.dropped
    raw = KittiRaw(root)
    K = np.asarray(G.scale_intrinsics(jnp.asarray(kitti_intrinsics(H, W), jnp.float64), w / W, h / H))
    for i, line in enumerate(lines):
        images, labels, K_i = src.snippet(i)
        assert images.shape == (3, h, w, 3) and labels.shape == (3, h, w)
        for k, f in enumerate((line.frame - 1, line.frame, line.frame + 1)):
            png = cv2.cvtColor(cv2.imread(str(raw.image_path(line.folder, f, "l"))), cv2.COLOR_BGR2RGB)
            expected = cv2.resize(png.astype(np.float32) / 255, (w, h), interpolation=cv2.INTER_AREA)
            np.testing.assert_allclose(images[k], expected, atol=1e-6)
        assert set(np.unique(labels)) <= set(range(19)) | {255}
        np.testing.assert_allclose(K_i, K, rtol=1e-6)
    # One epoch of batches visits every snippet exactly once.
    n = len(src)
    seen = np.concatenate([P.sample_indices(0, s, 2, n) for s in range(n // 2)])
    assert len(set(seen.tolist())) == len(seen)


def test_odometry_layout_loads(kitti_export):
    root, _ = kitti_export
    src = P.KittiSource(root, layout="odometry", split=root / "splits" / "synthetic_odom", height=h, width=w)
    batch = src.batch(0, len(src))
    assert batch["images"].shape == (len(src), 3, h, w, 3)
    assert np.isfinite(batch["images"]).all() and batch["images"].std() > 0.05


def test_sample_indices_are_epoch_permutations():
    n = 7
    stream = np.concatenate([P.sample_indices(3, s, 3, n) for s in range(7)])  # 21 samples = 3 epochs
    for e in range(3):
        assert sorted(stream[e * n : (e + 1) * n]) == list(range(n))
    assert not np.array_equal(stream[:n], stream[n : 2 * n])
    np.testing.assert_array_equal(P.sample_indices(3, 5, 3, n), stream[15:18])


@pytest.mark.float64
def test_flipped_snippet_is_consistent():
    """Reprojecting the flipped depth with the flipped K and the mirrored pose gives the
    mirrored correspondence of the original."""
    snip = SyntheticDrive(3, 3, h, w)[0]
    depth, T = snip["depth"][1].astype(np.float64), snip["T_src_tgt"][0].astype(np.float64)
    K = np.asarray(snip["K"], np.float64)
    images, labels, K_f = P.flip_snippet(snip["images"], snip["semantics"], K)
    np.testing.assert_array_equal(images[1], snip["images"][1][:, ::-1])
    np.testing.assert_array_equal(labels[1], snip["semantics"][1][:, ::-1])
    F = np.diag([-1.0, 1, 1, 1])
    uv, _, valid = G.reproject(jnp.asarray(depth), jnp.asarray(T), jnp.asarray(K))
    uv_f, _, valid_f = G.reproject(jnp.asarray(depth[:, ::-1].copy()), jnp.asarray(F @ T @ F), jnp.asarray(K_f))
    uv, uv_f = np.asarray(uv)[:, ::-1], np.asarray(uv_f)
    np.testing.assert_array_equal(np.asarray(valid)[:, ::-1], np.asarray(valid_f))
    np.testing.assert_allclose(uv_f[..., 0], w - 1 - uv[..., 0], atol=1e-9)
    np.testing.assert_allclose(uv_f[..., 1], uv[..., 1], atol=1e-9)


def test_augmentation_jitters_inputs_only(kitti_export):
    root, _ = kitti_export
    plain = _source(root, flip=False, jitter=False).batch(0, 4)
    aug = _source(root).batch(0, 4)
    np.testing.assert_array_equal(plain["inputs"], plain["images"])
    flipped = [not np.array_equal(a, p) for a, p in zip(aug["images"], plain["images"])]
    jittered = [not np.array_equal(a, i) for a, i in zip(aug["images"], aug["inputs"])]
    for b in range(4):  # each snippet is its plain self or its mirror, its semantics and K likewise
        mirror = flipped[b]
        img = plain["images"][b][:, :, ::-1] if mirror else plain["images"][b]
        np.testing.assert_array_equal(aug["images"][b], img)
        sem = plain["semantics"][b][:, :, ::-1] if mirror else plain["semantics"][b]
        np.testing.assert_array_equal(aug["semantics"][b], sem)
        cx = w - 1 - plain["K"][b, 0, 2] if mirror else plain["K"][b, 0, 2]
        assert aug["K"][b, 0, 2] == pytest.approx(cx)
    # Over a few batches both augmentations happen, and not always.
    draws = [_source(root).batch(s, 4) for s in range(1, 4)]
    jit = [not np.array_equal(d["images"][b], d["inputs"][b]) for d in draws for b in range(4)] + jittered
    assert 0 < sum(jit) < len(jit)


def test_color_jitter_identity_and_range():
    x = np.random.default_rng(0).random((3, 8, 10, 3), dtype=np.float32)
    same = P.color_jitter(x, brightness=1.0, contrast=1.0, saturation=1.0, hue=0.0)
    np.testing.assert_allclose(same, x, atol=1e-6)
    y = P.color_jitter(x, brightness=1.2, contrast=0.8, saturation=1.2, hue=0.1)
    assert y.min() >= 0 and y.max() <= 1 and np.abs(y - x).mean() > 0.02
    grey = np.repeat(x[..., :1], 3, axis=-1)  # hue and saturation leave grey alone
    np.testing.assert_allclose(P.color_jitter(grey, brightness=1.0, contrast=1.0, saturation=1.3, hue=0.1), grey,
                               atol=1e-5)


def test_resume_from_saved_position_gives_the_same_batches(kitti_export):
    root, _ = kitti_export
    with P.Prefetcher(_source(root), range(0, 7), 3, depth=3) as it:
        uninterrupted = dict(it)
    # A fresh process resuming at step 4 (the position a checkpoint at step 4 saves).
    with P.Prefetcher(_source(root), range(4, 7), 3) as it:
        resumed = dict(it)
    assert sorted(resumed) == [4, 5, 6]
    for step, batch in resumed.items():
        for key in batch:
            np.testing.assert_array_equal(batch[key], uninterrupted[step][key])


def test_rows_are_slices_of_the_global_batch(kitti_export):
    src = _source(kitti_export[0])
    full, part = src.batch(2, 4), src.batch(2, 4, rows=(1, 3))
    for key in full:
        np.testing.assert_array_equal(part[key], full[key][1:3])


def test_missing_semantics_fail_at_start(kitti_copy):
    lines = read_split(kitti_copy / "splits" / "synthetic")
    raw = KittiRaw(kitti_copy)
    first = raw.semantic_path(lines[1].folder, lines[1].frame + 1, "l")
    first.unlink()
    with pytest.raises(DataError, match=rf"{first}: semantic map of split line .*train_files.txt:2 not found"):
        _source(kitti_copy)
    assert len(_source(kitti_copy, semantics=False)) == len(lines)  # an RGB-only run does not need them
    with pytest.warns(UserWarning, match="skipping"):
        src = _source(kitti_copy, on_error="skip")
    # The missing map is frame t + 1 of line 2, t of line 3 and t - 1 of line 4.
    assert sorted(src.skipped) == [l.where for l in lines[1:4]] and len(src) == len(lines) - 3
    with pytest.raises(ValueError, match=r"semantic pattern '\{date\}.png'"):
        _source(kitti_copy, semantic_pattern="{date}.png")


def test_missing_image_fails_at_start(kitti_copy):
    lines = read_split(kitti_copy / "splits" / "synthetic")
    path = KittiRaw(kitti_copy).image_path(lines[0].folder, lines[0].frame, "l")
    path.unlink()
    # The line that takes it as its neighbour is dropped, and said; the line of the frame itself fails.
    with pytest.warns(UserWarning, match=r"1 of 5 split lines dropped: frame -1 or \+1 is not on disk"), \
            pytest.raises(DataError, match=rf"{path}: image of split line .*train_files.txt:1 .* not found"):
        _source(kitti_copy)


def test_corrupt_files_raise_or_are_skipped_and_counted(kitti_copy):
    lines = read_split(kitti_copy / "splits" / "synthetic")
    raw = KittiRaw(kitti_copy)
    bad_png = raw.image_path(lines[0].folder, lines[0].frame - 1, "l")  # only line 1 uses frame f - 1
    bad_png.write_bytes(b"not a png")
    bad_labels = raw.semantic_path(lines[-1].folder, lines[-1].frame, "l")  # lines -1 and -2 use it
    cv2.imwrite(str(bad_labels), np.full((H, W), 40, np.uint8))
    src = _source(kitti_copy)
    with pytest.raises(DataError, match=rf"{bad_png}: not a readable image"):
        src.snippet(0)
    with pytest.raises(DataError):
        src.batch(0, len(src))  # a whole epoch meets one of them
    with pytest.raises(DataError, match=rf"{bad_labels}: labels must be Cityscapes trainIds"):
        src.snippet(len(src) - 2)
    skip = _source(kitti_copy, on_error="skip")
    with pytest.warns(UserWarning, match="skipping an unreadable snippet"):
        for step in range(3):  # three epochs: every snippet is drawn
            batch = skip.batch(step, len(skip))
    assert batch["images"].shape[0] == len(skip)
    assert sorted(skip.skipped) == sorted(l.where for l in (lines[0], lines[-2], lines[-1]))


def test_training_on_kitti_reports_skipped_snippets(kitti_copy, tmp_path, capsys):
    import dataclasses
    import json

    from sdjax.train import train
    from tests.train.tiny import TINY

    lines = read_split(kitti_copy / "splits" / "synthetic")
    KittiRaw(kitti_copy).image_path(lines[0].folder, lines[0].frame - 1, "l").write_bytes(b"broken")
    data = dataclasses.replace(TINY.data, source="kitti", root=str(kitti_copy), split=str(kitti_copy / "splits" / "synthetic"),
                               on_error="skip")
    config = dataclasses.replace(override(TINY, ["steps=3", "batch_size=2", "runtime.checkpoint_every=100"]), data=data)
    with pytest.warns(UserWarning, match="skipping"):
        last = train(config, tmp_path / "run", show_progress=False)
    assert last["step"] == 3 and np.isfinite(last["loss"])
    assert last["skipped_snippets"] == 1
    assert list(json.loads((tmp_path / "run" / "skipped.json").read_text())) == [lines[0].where]
    assert "skipped 1 unreadable snippet" in capsys.readouterr().out


def test_config_errors_name_the_field(kitti_export):
    import dataclasses

    from sdjax.config import load_config

    with pytest.raises(ValueError, match=r"data.layout: expected 'raw' or 'odometry', got 'zip'"):
        load_config("kitti_eigen", ["data.layout=zip"])
    with pytest.raises(ValueError, match=r"data.on_error: expected 'raise' or 'skip'"):
        load_config("kitti_eigen", ["data.on_error=ignore"])
    with pytest.raises(ValueError, match=r"data.root: the KITTI source needs the dataset folder"):
        P.make_source(load_config("kitti_eigen"))
    config = load_config("kitti_odom", [f"data.root={kitti_export[0]}", "height=48", "width=160",
                                        f"data.split={kitti_export[0] / 'splits' / 'synthetic_odom'}"])
    src = P.make_source(config)
    assert isinstance(src.layout, open_layout(kitti_export[0], "odometry").__class__) and len(src) == 5
    with pytest.raises(DataError, match=r"KITTI root folder not found"):
        P.make_source(dataclasses.replace(config, data=dataclasses.replace(config.data, root="/nonexistent")))


def test_an_image_of_another_size_than_its_calibration_is_refused(kitti_copy):
    lines = read_split(kitti_copy / "splits" / "synthetic")
    path = KittiRaw(kitti_copy).image_path(lines[0].folder, lines[0].frame, "l")
    cv2.imwrite(str(path), np.zeros((H // 2, W // 2, 3), np.uint8))
    src = _source(kitti_copy, semantics=False)
    with pytest.raises(DataError, match=rf"{path}: image is {H // 2} x {W // 2} but its calibration is for {H} x {W}"):
        src.snippet(0)


def test_dropped_lines_are_counted_aloud(kitti_copy):
    lines = read_split(kitti_copy / "splits" / "synthetic")
    KittiRaw(kitti_copy).image_path(lines[0].folder, lines[0].frame - 1, "l").unlink()
    with pytest.warns(UserWarning, match=r"1 of \d+ split lines dropped: frame -1 or \+1 is not on disk"):
        src = _source(kitti_copy, semantics=False)
    assert len(src.dropped) == 1
