"""What ``sdjax eval depth`` and ``sdjax eval pose`` do: gather the data, predict, score.

Data sources:

* ``synthetic``: held-out drives of the built-in world (seeds disjoint from training),
  rendered at the checkpoint's resolution, with dense exact depth, exact labels for the
  per-class breakdown, moving-object masks and exact poses. The networks see the noisy
  labels they were trained with.
* ``kitti``: the Eigen test split from KITTI raw (ground truth from ``export-gt`` or
  computed from the velodyne scans) or odometry sequences with their pose files.
* precomputed predictions (``pred_disps`` / ``pred``) scored against given ground truth.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from tqdm.auto import tqdm

from sdjax.evaluation import depth as D
from sdjax.evaluation import pose as P


class LazyFrames:
    """Images (or label maps) read from files on slicing, resized to ``height x width``."""

    def __init__(self, paths, height: int, width: int, *, labels: bool = False):
        self.paths, self.height, self.width, self.labels = list(paths), height, width, labels

    def __len__(self) -> int:
        return len(self.paths)

    def __getitem__(self, index):
        from sdjax.data.kitti.io import read_image, read_labels, resize_image, resize_labels

        if isinstance(index, slice):
            return np.stack([self[i] for i in range(*index.indices(len(self)))])
        path = self.paths[index]
        if self.labels:
            return resize_labels(read_labels(path), self.height, self.width)
        return resize_image(read_image(path), self.height, self.width)


def synthetic_drives(config, *, drives: int, frames: int):
    from sdjax.data.synthetic.dataset import SplitSpec, make_split

    return make_split("test", SplitSpec(drives, frames, config.height, config.width),
                      semantic_noise=config.data.semantic_noise)


def _save_json(path, results: dict) -> None:
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(results, indent=2))


def load_gt_depths(path) -> list[np.ndarray]:
    """A ground-truth file of ``export-gt`` or monodepth2 (``np.savez(..., data=...)``)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"--gt {path}: no such file")
    try:
        data = np.load(path, allow_pickle=True, encoding="latin1")["data"]
    except Exception as e:  # noqa: BLE001
        raise ValueError(f"--gt {path}: not a ground-truth .npz with a `data` array ({type(e).__name__}: {e})") from None
    return [np.asarray(d, np.float32) for d in data]


def eval_depth(checkpoint=None, *, data: str = "synthetic", root=None, split: str = "eigen", gt=None,
               pred_disps=None, drives: int = 2, frames: int = 24, scaling: str = "median", crop: str | None = None,
               figure=None, json_path=None, show_progress: bool = True) -> dict:
    """Depth metrics of a checkpoint (or of precomputed disparities); see the module docstring."""
    semantics_exact = dynamic = images_for_figure = None
    if pred_disps is not None:
        if gt is None:
            raise ValueError("--pred-disps needs --gt (a ground-truth .npz, e.g. from `sdjax kitti export-gt`)")
        path = Path(pred_disps)
        if not path.is_file():
            raise ValueError(f"--pred-disps {path}: no such file")
        disps = np.load(path)
        gts = load_gt_depths(gt)
        if len(disps) != len(gts):
            raise ValueError(f"--pred-disps {path} holds {len(disps)} predictions but --gt {gt} holds {len(gts)} "
                             "ground-truth maps; they must be the same frames in the same order")
        preds = [1.0 / np.maximum(np.asarray(d, np.float64), 1e-9) for d in disps]
        crop = crop or "garg"
        source = {"predictions": str(path), "gt": str(gt)}
    else:
        from sdjax.evaluation.inference import predict_depths
        from sdjax.train.checkpoint import load_trained

        model, params, config, step = load_trained(checkpoint)
        bar = tqdm(desc="predict depth", unit="image", disable=not show_progress)
        if data == "synthetic":
            frames_all = [d.frame(i) for d in synthetic_drives(config, drives=drives, frames=frames) for i in range(frames)]
            images = np.stack([f["rgb"] for f in frames_all])
            bar.total = len(images)
            preds = list(predict_depths(model, params, images, np.stack([f["semantics"] for f in frames_all]), progress=bar))
            gts = [f["depth"] for f in frames_all]
            semantics_exact = [f["semantics_exact"] for f in frames_all]
            dynamic = [f["dynamic"] for f in frames_all]
            images_for_figure = images
            crop = crop or "none"
            source = {"data": "synthetic test drives", "drives": drives, "frames": frames}
        elif data == "kitti":
            from sdjax.data.kitti import KittiRaw, export_gt_depths, read_split

            if not root:
                raise ValueError("--data kitti needs --root (the KITTI raw folder)")
            raw = KittiRaw(root, semantic_pattern=config.data.semantic_pattern or None)
            lines = read_split(split, "test")
            images = LazyFrames([raw.image_path(l.folder, l.frame, l.side) for l in lines], config.height, config.width)
            sem_maps = None
            if config.depth.semantic_encoder:
                sem_maps = LazyFrames([raw.semantic_path(l.folder, l.frame, l.side) for l in lines], config.height,
                                      config.width, labels=True)
            bar.total = len(images)
            preds = list(predict_depths(model, params, images, sem_maps, progress=bar))
            if gt is None:
                gt = Path(checkpoint) / f"gt_depths_{Path(str(split)).stem}.npz"
                export_gt_depths(raw, lines, gt, show_progress=show_progress)
            gts = load_gt_depths(gt)
            if len(gts) != len(preds):
                raise ValueError(f"--gt {gt} holds {len(gts)} maps but split {split} has {len(preds)} frames")
            images_for_figure = images
            crop = crop or "garg"
            source = {"data": "kitti", "root": str(root), "split": str(split), "gt": str(gt)}
        else:
            raise ValueError(f"--data: expected 'synthetic' or 'kitti', got {data!r}")
        bar.close()
        source |= {"checkpoint": str(checkpoint), "step": step}
    results = D.evaluate_depth(preds, gts, crop=crop, scaling=scaling, semantics=semantics_exact, dynamic=dynamic)
    results |= {"scaling": scaling, "crop": crop, **source}
    if pred_disps is None:
        results["range"] = D.range_statistics(preds, gts, config.depth.depth_range())
    if figure and images_for_figure is not None:
        picks = np.linspace(0, len(gts) - 1, min(4, len(gts))).astype(int)
        rows = []
        for i in picks:
            pred = D.resize_to(np.asarray(preds[i], np.float64), gts[i].shape)
            m = gts[i] > 0
            ratio = np.median(gts[i][m]) / np.median(pred[m]) if scaling != "none" else 1.0
            rows.append((images_for_figure[int(i)], pred * ratio, gts[i]))
        from sdjax.evaluation.figures import depth_strip

        results["figure"] = str(depth_strip(figure, rows))
    _save_json(json_path, results)
    return results


def eval_pose(checkpoint=None, *, data: str = "synthetic", root=None, sequences=(9, 10), pred=None, gt=None,
              drives: int = 1, frames: int = 150, out_dir=None, json_path=None, show_progress: bool = True) -> dict:
    """Pose metrics per sequence (a checkpoint's predictions, or a trajectory file against a
    ground-truth file); writes trajectories in KITTI and TUM formats and a top-view plot
    under ``out_dir`` when given."""
    from sdjax.data.kitti.layout import read_poses

    runs: dict[str, tuple[np.ndarray, np.ndarray]] = {}  # name -> (gt T_w_c, predicted pairs)
    if pred is not None:
        if gt is None:
            raise ValueError("--pred needs --gt (the ground-truth poses in KITTI format)")
        T_pred, T_gt = read_poses(pred), read_poses(gt)
        if len(T_pred) != len(T_gt):
            raise ValueError(f"--pred {pred} has {len(T_pred)} poses but --gt {gt} has {len(T_gt)}; "
                             "one pose per frame in both")
        runs[Path(pred).stem] = (T_gt, P.relative_poses(T_pred))
        source = {"predictions": str(pred), "gt": str(gt)}
    else:
        from sdjax.evaluation.inference import predict_pair_poses
        from sdjax.train.checkpoint import load_trained

        model, params, config, step = load_trained(checkpoint)
        if data == "synthetic":
            for k, drive in enumerate(synthetic_drives(config, drives=drives, frames=frames)):
                bar = tqdm(total=frames, desc=f"render + predict drive {k + 1}", unit="frame", disable=not show_progress)
                images = []
                for i in range(frames):
                    images.append(drive.frame(i)["rgb"])
                    bar.update(1)
                bar.close()
                runs[f"synthetic_{k + 1}"] = (drive.world.T_w_c.astype(np.float64),
                                              predict_pair_poses(model, params, np.stack(images)))
            source = {"data": "synthetic test drives", "drives": drives, "frames": frames}
        elif data == "kitti":
            from sdjax.data.kitti import KittiOdometry

            if not root:
                raise ValueError("--data kitti needs --root (the KITTI odometry folder)")
            odo = KittiOdometry(root)
            for seq in sequences:
                folder = str(seq)
                frames_on_disk = sorted(odo.frames(folder, "l"))
                T_gt = odo.poses(folder)
                if len(frames_on_disk) != len(T_gt):
                    raise ValueError(f"sequence {int(seq):02d}: {len(frames_on_disk)} images but {len(T_gt)} poses")
                images = LazyFrames([odo.image_path(folder, f, "l") for f in frames_on_disk], config.height, config.width)
                bar = tqdm(total=len(images) - 2, desc=f"predict poses {int(seq):02d}", unit="frame",
                           disable=not show_progress)
                runs[f"{int(seq):02d}"] = (T_gt, predict_pair_poses(model, params, images, progress=bar))
                bar.close()
            source = {"data": "kitti", "root": str(root)}
        else:
            raise ValueError(f"--data: expected 'synthetic' or 'kitti', got {data!r}")
        source |= {"checkpoint": str(checkpoint), "step": step}
    results: dict = {"sequences": {}, **source}
    for name, (T_gt, pairs) in runs.items():
        r = P.evaluate_pose(T_gt, pairs)
        trajectory = r.pop("trajectory")
        if out_dir:
            out = Path(out_dir)
            r["trajectory_kitti"] = str(P.write_kitti(out / f"{name}_pred.txt", trajectory))
            r["trajectory_tum"] = str(P.write_tum(out / f"{name}_pred_tum.txt", trajectory))
            P.write_kitti(out / f"{name}_gt.txt", T_gt)
            P.write_tum(out / f"{name}_gt_tum.txt", T_gt)
            from sdjax.evaluation.figures import trajectory_plot

            r["figure"] = str(trajectory_plot(out / f"{name}_trajectory.png",
                                              {"ground truth": T_gt, "prediction (Sim(3)-aligned)": trajectory},
                                              title=f"{name}: ATE {r['ate_rmse']:.2f} m"))
        results["sequences"][name] = r
    # The headline numbers (the JSON's top level): the mean over sequences.
    for key in ("ate_5_mean", "ate_5_std", "ate_3_mean", "ate_3_std", "ate_rmse", "t_err", "r_err", "t_angle_mean"):
        results[key] = float(np.mean([r[key] for r in results["sequences"].values()]))
    _save_json(json_path, results)
    return results
