"""Does a trained pose net turn? Its rotation gain against Mean Odom.'s, and whether the
objective prefers the true rotation at the trained model.

    python experiments/pose_rotation.py --checkpoint runs/demo
    python experiments/pose_rotation.py --checkpoint runs/demo --json runs/pose_rotation.json

For a run on the synthetic world (``sdjax train`` or ``sdjax demo``):

1. The rotation gain (``sdjax.evaluation.rotation_gain``: the least-squares share of the
   true frame-to-frame rotation a prediction has; 1 right, 0 none) of the run's pose net
   and of Mean Odom. on the held-out pose drives (the main job's: ``--pose-drives`` of
   ``--pose-frames``) and on the run's own training drives (the worlds it trained on),
   with the true and the predicted mean yaw per frame.
2. At the trained model, the run's objective (its ``loss`` config) on every ``--every``-th
   snippet of its training drives, with the trained depth and four pose variants: the
   prediction; its rotations replaced by the true ones (its translations kept); the true
   rotations mirrored; the true poses with the predicted translations' lengths (the
   prediction's scale). Per variant, the mean change of the total and of ``L_img`` against
   the prediction, and the share of snippets where the total is lower.

Section 1 also says where the translation's direction goes wrong
(``sdjax.evaluation.sideways_coupling``): the sideways error's std, its fit on the true yaw
and on the yaw error (degrees of sideways error per degree), and what the fit leaves; and
which part of the prediction its 5-frame ATE comes from (``sdjax.evaluation.ate_parts``:
the ATE with the true rotation, the true translation direction or the true translation
length put in), beside Mean Odom.'s.

A gain near 0 while the true pose (at the prediction's scale) lowers the objective means
the network has not learned what the loss asks for (budget, data); a loss that does not
prefer the true pose points at the loss. The true rotations with the predicted
translations can score worse than the prediction: a net that turns too little makes up
for it with sideways translation, which the true rotation then adds to.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from sdjax import losses
from sdjax.data.synthetic.dataset import SplitSpec, make_split
from sdjax.evaluation import (ate_parts, mean_odometry, relative_poses, rotation_gain, sideways_coupling, snippet_ate,
                              yaw_degrees)
from sdjax.evaluation.pose import ATE_PARTS
from sdjax.jobs.evaluate import TrainedRun, synthetic_drives
from sdjax.models import predict_pair_poses
from sdjax.train.step import forward

VARIANTS = ("prediction", "true rotation, predicted translation", "true rotation mirrored",
            "true pose at the predicted scale")


def gains(run: TrainedRun, drives) -> list[dict]:
    """Section 1 for ``drives`` (``(name, SyntheticDrive)`` pairs)."""
    rows = []
    for name, drive in drives:
        images = np.stack([drive.frame(i)["rgb"] for i in range(drive.length)])
        gt = drive.world.T_w_c.astype(np.float64)
        true_rel, pred_rel = relative_poses(gt), np.asarray(predict_pair_poses(run.model, run.params, images), np.float64)
        rows.append({"drive": name, "frames": drive.length, "rotation_gain": rotation_gain(true_rel, pred_rel),
                     "mean_odom_rotation_gain": rotation_gain(true_rel, mean_odometry(gt)),
                     "true_yaw_deg_per_frame": float(np.abs(yaw_degrees(true_rel)).mean()),
                     "predicted_yaw_deg_per_frame": float(np.abs(yaw_degrees(pred_rel)).mean()),
                     "sideways": sideways_coupling(true_rel, pred_rel),
                     "ate_5_parts": ate_parts(true_rel, pred_rel) if drive.length >= 5 else None,
                     "mean_odom_ate_5": (float(np.mean(snippet_ate(true_rel, mean_odometry(gt), 5)))
                                         if drive.length >= 5 else None)})
    return rows


def variants(T_pred: np.ndarray, T_true: np.ndarray) -> dict[str, np.ndarray]:
    """The four ``[2, 4, 4]`` target-to-source pose variants of section 2."""
    out = {"prediction": T_pred}
    v = T_pred.copy()
    v[:, :3, :3] = T_true[:, :3, :3]
    out["true rotation, predicted translation"] = v
    v = T_pred.copy()
    v[:, :3, :3] = np.transpose(T_true[:, :3, :3], (0, 2, 1))
    out["true rotation mirrored"] = v
    v = T_true.copy()
    length = np.linalg.norm(T_true[:, :3, 3], axis=-1, keepdims=True)
    v[:, :3, 3] *= np.linalg.norm(T_pred[:, :3, 3], axis=-1, keepdims=True) / np.maximum(length, 1e-9)
    out["true pose at the predicted scale"] = v
    return out


def objective_at_truth(run: TrainedRun, drives, *, every: int) -> dict:
    """Section 2 on the snippets ``0, every, 2 every, ...`` of each drive (``drive[j]``)."""
    config = run.config
    objective = jax.jit(lambda im, d, T, s, K: losses.objective(im, d, T, s, K, config=config.loss)[:2])
    changes = {name: [] for name in VARIANTS}
    for drive in drives:
        for j in range(0, len(drive), every):  # snippet j: frames j, j + 1 (the target), j + 2
            snippet = drive[j]
            batch = {"images": jnp.asarray(snippet["images"][None], jnp.float32),
                     "semantics": jnp.asarray(snippet["semantics"][None])}
            depths, T = forward(run.model, run.params, batch)
            depths = [d[0] for d in depths]
            K = jnp.asarray(snippet["K"], jnp.float32)
            scores = {name: objective(batch["images"][0], depths, jnp.asarray(T_v, jnp.float32), batch["semantics"][0], K)
                      for name, T_v in variants(np.asarray(T[0], np.float64),
                                                np.asarray(snippet["T_src_tgt"], np.float64)).items()}
            base_total, base_terms = scores["prediction"]
            for name, (total, terms) in scores.items():
                changes[name].append((float(total - base_total), float(terms["img"] - base_terms["img"])))
    return {name: {"snippets": len(c), "total_change": float(np.mean([a for a, _ in c])),
                   "img_change": float(np.mean([b for _, b in c])),
                   "lower_share": float(np.mean([a < 0 for a, _ in c]))} for name, c in changes.items()}


def report(checkpoint, *, pose_drives: int, pose_frames: int, every: int) -> dict:
    run = TrainedRun.load(checkpoint)
    c, d = run.config, run.config.data
    if d.source != "synthetic":
        raise SystemExit(f"--checkpoint {checkpoint}: a run on data.source={d.source!r}; this experiment needs the "
                         "synthetic world's true poses (data.source='synthetic')")
    train = make_split("train", SplitSpec(d.train_drives, d.frames_per_drive, c.height, c.width), motion=d.motion,
                       semantic_noise=d.semantic_noise)
    held_out = synthetic_drives(c, drives=pose_drives, frames=pose_frames)
    named = [(f"held-out {k + 1}", x) for k, x in enumerate(held_out)] + [(f"training {k + 1}", x) for k, x in enumerate(train)]
    return {"checkpoint": str(checkpoint), "step": run.step, "motion": d.motion, "gains": gains(run, named),
            "objective": objective_at_truth(run, train, every=every)}


def markdown(r: dict) -> str:
    lines = [f"{r['checkpoint']} (step {r['step']}, motion {r['motion']})", "",
             "| drive | frames | rotation gain | Mean Odom.'s | true yaw (deg/frame) | predicted yaw (deg/frame) "
             "| sideways error std (deg) | per deg of true yaw | per deg of yaw error | left |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    lines += [f"| {g['drive']} | {g['frames']} | {g['rotation_gain']:.3f} | {g['mean_odom_rotation_gain']:.3f} | "
              f"{g['true_yaw_deg_per_frame']:.3f} | {g['predicted_yaw_deg_per_frame']:.3f} | "
              f"{g['sideways']['error_std']:.2f} | {g['sideways']['per_true_yaw']:+.2f} | "
              f"{g['sideways']['per_yaw_error']:+.2f} | {g['sideways']['residual_std']:.2f} |" for g in r["gains"]]
    lines += ["", "| drive | 5-frame ATE (m) | with the true rotation | with the true direction | with the true length "
              "| Mean Odom.'s |", "|---|---|---|---|---|---|"]
    lines += [f"| {g['drive']} | " + " | ".join(f"{g['ate_5_parts'][k]:.4f}" for k in ATE_PARTS)
              + f" | {g['mean_odom_ate_5']:.4f} |" for g in r["gains"] if g["ate_5_parts"]]
    lines += ["", "| poses (trained depth, training snippets) | total - prediction's | L_img - prediction's | total lower on |",
              "|---|---|---|---|"]
    lines += [f"| {name} | {v['total_change']:+.5f} | {v['img_change']:+.5f} | {100 * v['lower_share']:.0f} % of "
              f"{v['snippets']} |" for name, v in r["objective"].items()]
    return "\n".join(lines)


def _at_least(minimum: int, flag: str):
    def parse(text: str) -> int:
        value = int(text)
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{flag}: expected at least {minimum}, got {value}")
        return value
    return parse


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", required=True, help="a training workdir on the synthetic world (or its checkpoints/)")
    parser.add_argument("--pose-drives", type=_at_least(1, "--pose-drives"), default=1, help="held-out pose drives (default: 1, the main job's)")
    parser.add_argument("--pose-frames", type=_at_least(5, "--pose-frames"), default=150, help="frames per held-out pose drive (default: 150, the main job's)")
    parser.add_argument("--every", type=_at_least(1, "--every"), default=2, help="every how many-th training snippet is scored (default: 2)")
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args(argv)
    if not Path(args.checkpoint).is_dir():
        parser.error(f"--checkpoint {args.checkpoint}: no such directory")
    r = report(args.checkpoint, pose_drives=args.pose_drives, pose_frames=args.pose_frames, every=args.every)
    print(markdown(r))
    if args.json:
        Path(args.json).write_text(json.dumps(r, indent=2))
    return r


if __name__ == "__main__":
    main()
