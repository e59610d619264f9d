"""KITTI's annotated depth (``data_depth_annotated``): the reader, export-gt, monodepth2's
eigen_benchmark scoring; on synthetic maps and on the real annotated frame in ``../shared``
(KITTI, CC BY-NC-SA 3.0; Uhrig et al., 3DV 2017)."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from sdjax.data.errors import DataError
from sdjax.data.kitti import SplitLine, annotated_path, export_annotated_depths, read_annotated_depth
from sdjax.jobs import eval_depth

ROOT = Path(__file__).resolve().parents[3]
REAL = ROOT.parent / "shared" / "data" / "kitti_real" / "annotated"
DRIVE = "2011_09_26/2011_09_26_drive_0009_sync"


def _png(path: Path, depth: np.ndarray) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), np.round(depth * 256).astype(np.uint16))
    return path


def _kitti_layout(root: Path, frame: int, depth: np.ndarray, part: str = "val") -> Path:
    return _png(root / part / DRIVE.split("/")[1] / "proj_depth" / "groundtruth" / "image_02" / f"{frame:010d}.png",
                depth)


def _scene(h=60, w=200, seed=0):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(2, 95, (h, w)).astype(np.float32)
    depth[rng.random((h, w)) < 0.8] = 0  # about a fifth measured, as KITTI's
    return depth


def test_reader_and_both_layouts(tmp_path):
    depth = _scene()
    line = SplitLine(DRIVE, 7, "l")
    written = _kitti_layout(tmp_path / "annotated", 7, depth, part="train")
    assert annotated_path(line, annotated=tmp_path / "annotated") == written
    got = read_annotated_depth(written)
    assert got.dtype == np.float32 and got.shape == depth.shape
    np.testing.assert_allclose(got, np.round(depth * 256) / 256, atol=0)
    assert np.array_equal(got > 0, depth > 0)
    # monodepth2's layout: inside the raw drive folder.
    inside = _png(tmp_path / "raw" / DRIVE / "proj_depth" / "groundtruth" / "image_02" / "0000000007.png", depth)
    assert annotated_path(line, raw=tmp_path / "raw") == inside


def test_bad_maps_name_the_file(tmp_path):
    eight_bit = tmp_path / "eight.png"
    cv2.imwrite(str(eight_bit), np.full((10, 10), 9, np.uint8))
    with pytest.raises(DataError, match=r"eight.png: expected a single-channel 16-bit PNG"):
        read_annotated_depth(eight_bit)
    with pytest.raises(DataError, match=r"missing.png: annotated depth map not found"):
        read_annotated_depth(tmp_path / "missing.png")
    empty = _png(tmp_path / "empty.png", np.zeros((10, 10)))
    with pytest.raises(DataError, match="no measurement"):
        read_annotated_depth(empty)
    garbled = tmp_path / "garbled.png"
    garbled.write_bytes(b"\x89PNG not really")
    with pytest.raises(DataError, match="garbled.png: not a readable PNG"):
        read_annotated_depth(garbled)


def test_export_gt_cli_and_the_benchmark_protocol(tmp_path):
    """export-gt writes kind=annotated; eval depth then scores every annotated pixel (no
    Garg crop, no 80 m cap on the ground truth), as monodepth2's evaluate_depth.py."""
    depths = [_scene(seed=s) for s in (1, 2)]
    for frame, d in zip((5, 6), depths):
        _kitti_layout(tmp_path / "annotated", frame, d)
    split = tmp_path / "test_files.txt"
    split.write_text(f"{DRIVE} 5 l\n{DRIVE} 6 l\n")
    run = subprocess.run([sys.executable, "-m", "sdjax", "kitti", "export-gt", "--split", str(split), "--annotated",
                          str(tmp_path / "annotated"), "--out", str(tmp_path / "gt.npz"), "--no-progress"],
                         cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    assert "2 annotated ground-truth depth maps" in run.stdout
    with np.load(tmp_path / "gt.npz", allow_pickle=True) as f:
        assert str(f["kind"]) == "annotated" and list(f["files"]) == [f"{DRIVE} 5 l", f"{DRIVE} 6 l"]
        gts = f["data"]
    np.testing.assert_allclose(gts[1], np.round(depths[1] * 256) / 256)
    # A prediction exact inside the Garg crop and 2x off above it (rows the crop drops):
    # the benchmark protocol sees the error, the LiDAR protocol (same maps, kind=lidar) not.
    quantised = [np.round(d * 256) / 256 for d in depths]
    preds = []
    for g in quantised:
        p = np.where(g > 0, g, 20.0)
        p[: int(0.40810811 * g.shape[0])] *= 2
        preds.append(1.0 / p)
    np.save(tmp_path / "disps.npy", np.stack(preds))
    bench = eval_depth(pred_disps=tmp_path / "disps.npy", gt=tmp_path / "gt.npz", show_progress=False)
    assert bench["crop"] == "none" and bench["gt_cap"] == "none" and bench["abs_rel"] > 0.1
    np.savez(tmp_path / "lidar.npz", data=np.stack(quantised))  # monodepth2's file: no kind, so LiDAR
    eigen = eval_depth(pred_disps=tmp_path / "disps.npy", gt=tmp_path / "lidar.npz", show_progress=False)
    assert eigen["crop"] == "garg" and eigen["abs_rel"] < 1e-6
    # Ground truth beyond 80 m is scored in the benchmark protocol (the prediction is capped at 80).
    assert max(float(g.max()) for g in quantised) > 80


def test_export_gt_without_a_source_folder_is_refused(tmp_path, sdjax_cli):
    split = tmp_path / "test_files.txt"
    split.write_text(f"{DRIVE} 5 l\n")
    code, _, err = sdjax_cli("kitti", "export-gt", "--split", split, "--source", "annotated", "--out", tmp_path / "gt.npz")
    assert code != 0 and "--annotated" in err and not (tmp_path / "gt.npz").exists()
    code, _, err = sdjax_cli("kitti", "export-gt", "--split", split, "--annotated", tmp_path / "nowhere", "--out",
                             tmp_path / "gt.npz")
    assert code == 2 and "0000000005.png: annotated depth map not found" in err


@pytest.mark.skipif(not REAL.is_dir(), reason=f"no real annotated frame at {REAL} (../shared is absent)")
def test_the_real_annotated_frame(tmp_path):
    depth = read_annotated_depth(REAL / "depth" / "0000000005.png")
    image = cv2.imread(str(REAL / "rgb" / "0000000005.png"))
    assert depth.shape == image.shape[:2] == (375, 1242)
    valid = depth > 0
    assert 0.1 < valid.mean() < 0.35  # the README: about 20 %
    assert 1 < np.median(depth[valid]) < 40 and depth.max() < 120
    assert np.allclose(depth * 256, np.round(depth * 256))  # a 16-bit PNG / 256
    assert valid[:100].mean() < 0.02 < valid[200:].mean()  # measurements below the horizon, none in the sky
    # Placed in KITTI's layout, it exports and scores itself perfectly.
    target = tmp_path / "annotated" / "val" / "2011_09_26_drive_0009_sync" / "proj_depth" / "groundtruth" / "image_02"
    target.mkdir(parents=True)
    shutil.copy(REAL / "depth" / "0000000005.png", target / "0000000005.png")
    out = export_annotated_depths([SplitLine(DRIVE, 5, "l")], tmp_path / "gt.npz", annotated=tmp_path / "annotated",
                                  show_progress=False)
    np.save(tmp_path / "disps.npy", (1.0 / np.where(valid, depth, 30.0))[None])
    r = eval_depth(pred_disps=tmp_path / "disps.npy", gt=out, show_progress=False)
    # Not exactly 0: the prediction is capped at 80 m and this frame's annotation reaches 84.9.
    assert 0 < r["abs_rel"] < 1e-3 and r["a1"] == 1.0 and depth.max() > 80
    json.dumps(r)  # JSON-ready
