"""Probes every command with damaged copies of its inputs and counts what happens.

    python experiments/probe_faults.py --workdir runs/probe [--json runs/probe/probe.json]

A tiny synthetic export in KITTI's layouts and a tiny trained checkpoint are made first;
then each case copies what it needs, damages it, runs the ``sdjax`` command line in a
subprocess and classifies the outcome:

* ``clear``: a non-zero exit with an error line naming what it must name (a file, a key,
  a flag), no traceback;
* ``worked``: exit 0 where the input is fine or recoverable, and the case's own check of
  the result passes;
* ``traceback``: a Python traceback on stderr;
* ``silent``: exit 0 where the input is bad (a wrong result returned as success);
* ``lost``: the command damaged or dropped data (the case's check says what).

Prints a table of every case and the counts; exits 1 unless every case is clear or worked.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from sdjax.data.kitti import KittiRaw, read_poses, read_split
from sdjax.data.synthetic.export import export
from sdjax.evaluation import write_kitti, write_tum

TINY = ["--config", "synthetic_small", "--set", "height=32", "--set", "width=96", "--set", "batch_size=2",
        "--set", "depth.width=0.125", "--set", "pose_width=0.125", "--set", "log_every=1",
        "--set", "data.train_drives=1", "--set", "data.frames_per_drive=6", "--set", "data.workers=1"]


@dataclass
class Case:
    name: str
    argv: Callable[[Path], list]  # the command, given a fresh case folder
    expect: str  # "error": must fail clearly; "ok": must work
    names: Callable[[Path], list] = field(default=lambda d: [])  # what the error must mention
    check: Callable[[Path, subprocess.CompletedProcess], str | None] = field(default=lambda d, r: None)
    # check returns None when all is well, "lost: ..." or "wrong: ..." otherwise


def _run(argv, timeout=600) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "sdjax", *map(str, argv)], capture_output=True, text=True,
                          timeout=timeout)


def classify(case: Case, d: Path, run: subprocess.CompletedProcess) -> tuple[str, str]:
    if "Traceback" in run.stderr:
        return "traceback", run.stderr.strip().splitlines()[-1][:160]
    verdict = case.check(d, run)
    if verdict and verdict.startswith("lost"):
        return "lost", verdict
    if case.expect == "error":
        if run.returncode == 0:
            return "silent", verdict or "exit 0 on bad input"
        last = (run.stderr.strip().splitlines() or [""])[-1]
        missing = [str(n) for n in case.names(d) if str(n) not in run.stderr]
        return ("unclear", f"does not name {missing}: {last[:140]}") if missing else ("clear", last[:160])
    if run.returncode != 0:
        return "unclear", (run.stderr.strip().splitlines() or [""])[-1][:160]
    return ("silent", verdict) if verdict else ("worked", (run.stdout.strip().splitlines() or [""])[-1][:160])


# --- the inputs -----------------------------------------------------------------------------

def _save_poses(path: Path, T: np.ndarray) -> Path:
    path.write_text("".join(" ".join(f"{v:.9e}" for v in t[:3].ravel()) + "\n" for t in T))
    return path


def _npy(d: Path, array, name="pred.npy") -> Path:
    np.save(d / name, array)
    return d / name


def _damage_checkpoint(run: Path) -> None:
    latest = max(int(p.name) for p in (run / "checkpoints").iterdir() if p.name.isdigit())
    for f in (run / "checkpoints" / str(latest) / "state").rglob("*"):
        if f.is_file() and f.stat().st_size > 100:
            f.write_bytes(f.read_bytes()[:100])


def cases(base: Path) -> list[Case]:
    data, ckpt = base / "data", base / "trained"
    gt_poses = read_poses(resources.files("sdjax.data.trajectories") / "09.txt")[:130]
    split = data / "splits" / "synthetic"

    def copy_run(d: Path) -> Path:
        shutil.copytree(ckpt, d / "run")
        return d / "run"

    def copy_data(d: Path) -> Path:
        shutil.copytree(data, d / "data")
        return d / "data"

    def gt_file(d: Path, n=2) -> Path:
        np.savez(d / "gt.npz", data=np.full((n, 32, 96), 10.0, np.float32))
        return d / "gt.npz"

    def poses(d: Path, T=None, name="pred.txt") -> Path:
        _save_poses(d / "gt.txt", gt_poses)
        return _save_poses(d / name, gt_poses if T is None else T)

    def damaged_poses(fn):
        def make(d):
            T = gt_poses.copy()
            fn(T)
            return poses(d, T)
        return make

    def tum(d: Path, name: str, damage=None) -> Path:
        write_tum(d / "gt_tum.txt", gt_poses)
        lines = (d / "gt_tum.txt").read_text().splitlines()
        (d / name).write_text("\n".join(lines if damage is None else damage(lines)) + "\n")
        return d / name

    def raw_image(root: Path, k=0) -> Path:
        line = read_split(root / "splits" / "synthetic")[k]
        return KittiRaw(root).image_path(line.folder, line.frame, "l")

    def test_scan(root: Path) -> Path:
        line = read_split(root / "splits" / "synthetic", "test")[0]
        return KittiRaw(root).velodyne_path(line.folder, line.frame)

    def kitti_train(d, damage=None, extra=()):
        root = copy_data(d)
        if damage:
            damage(root)
        # 8 steps of 2: more than an epoch of the split, so the damaged snippet is drawn.
        return ["train", *TINY, "--set", "steps=8", "--set", "data.source=kitti", "--set", f"data.root={root}",
                "--set", f"data.split={root / 'splits' / 'synthetic'}", *extra, "--workdir", d / "w", "--no-progress"]

    def resumed_ok(d, r):
        from sdjax.train import load_trained

        try:
            load_trained(d / "run")
        except Exception as e:  # noqa: BLE001
            return f"lost: the run's latest checkpoint does not load after the rerun ({e})"
        return None

    def clash_check(d, r):
        written = sorted(p.name for p in (d / "out").glob("*.npy")) if (d / "out").exists() else []
        return f"lost: {len(written)} outputs written before refusing" if written else None

    def make_clash(d):
        for sub in ("a", "b"):
            (d / sub).mkdir()
            shutil.copy(raw_image(data), d / sub / "0001.png")
        return ["predict", d / "a", d / "b", "--checkpoint", ckpt, "--out", d / "out", "--semantics", d / "a",
                "--no-progress"]

    def labels_in_place(d):
        (d / "labels").mkdir()
        cv2.imwrite(str(d / "labels" / "x.png"), np.array([[7, 26]], np.uint8))
        return ["kitti", "convert-labels", "--input", d / "labels", "--out", d / "labels", "--no-progress"]

    def labels_kept(d, r):
        now = cv2.imread(str(d / "labels" / "x.png"), cv2.IMREAD_UNCHANGED)
        return None if now is not None and now.tolist() == [[7, 26]] else "lost: the labelIds were overwritten"

    def locked(d):
        (d / "w").mkdir()
        holder = subprocess.Popen([sys.executable, "-c", "import sys, time; from pathlib import Path; "
                                   "from sdjax.train.loop import _workdir_lock\n"
                                   f"with _workdir_lock(Path({str(d / 'w')!r})):\n"
                                   "    print('held', flush=True); time.sleep(120)"], stdout=subprocess.PIPE, text=True)
        holder.stdout.readline()
        d.joinpath("holder.pid").write_text(str(holder.pid))
        return ["train", *TINY, "--set", "steps=2", "--workdir", d / "w", "--no-progress"]

    def release(d, r):
        import os
        import signal

        os.kill(int(d.joinpath("holder.pid").read_text()), signal.SIGKILL)
        return None

    ev_disp = lambda arr: lambda d: ["eval", "depth", "--pred-disps", _npy(d, arr), "--gt", gt_file(d)]  # noqa: E731
    out: list[Case] = [
        # train: workdirs, configs, data
        Case("train: workdir is a file", lambda d: (d.joinpath("f").write_text("x"),
             ["train", *TINY, "--workdir", d / "f"])[1], "error", lambda d: [d / "f"]),
        Case("train: workdir in use", locked, "error", lambda d: ["in use"], release),
        *[Case(f"train: --set {a}", lambda d, a=a: ["train", *TINY, "--set", a, "--workdir", d / "w"], "error",
               lambda d, k=k: [k])
          for a, k in (("loss.road_classes=0,99", "road_classes"), ("lr=inf", "lr"), ("loss.w_ss=nan", "w_ss"),
                       ("seed=-1", "seed"), ("pose_width=nan", "pose_width"), ("width=100000", "width"),
                       ("stepz=3", "stepz"), ("depth.width=abc", "depth.width"), ("batch_size=0", "batch_size"),
                       ("data.semantic_noise=nan", "semantic_noise"), ("loss.terms=img,flow", "terms"))],
        Case("train: --config missing", lambda d: ["train", "--config", "nope", "--workdir", d / "w"], "error",
             lambda d: ["nope"]),
        Case("train: kitti without root", lambda d: ["train", *TINY, "--set", "data.source=kitti", "--workdir",
             d / "w"], "error", lambda d: ["data.root"]),
        Case("train: kitti root missing", lambda d: ["train", *TINY, "--set", "data.source=kitti", "--set",
             "data.root=/nonexistent", "--workdir", d / "w"], "error", lambda d: ["/nonexistent"]),
        Case("train: corrupt PNG", lambda d: kitti_train(d, lambda r: raw_image(r).write_bytes(b"not a png")),
             "error", lambda d: [raw_image(d / "data")]),
        Case("train: truncated JPEG", lambda d: kitti_train(d, lambda r: (
             cv2.imwrite(str(raw_image(r).with_suffix(".jpg")), cv2.imread(str(raw_image(r)))),
             raw_image(r).with_suffix(".jpg").write_bytes(raw_image(r).with_suffix(".jpg").read_bytes()[:300]),
             [p.rename(p.with_suffix(".jpg")) for p in raw_image(r).parent.glob("*.png")])),
             "error", lambda d: ["truncated JPEG"]),
        Case("train: image of the wrong size", lambda d: kitti_train(d, lambda r: cv2.imwrite(
             str(raw_image(r)), np.zeros((16, 48, 3), np.uint8)), extra=["--set", "depth.semantic_encoder=false",
                                                                       "--set", "loss.terms=img,smooth"]),
             "error", lambda d: [raw_image(d / "data"), "calibration"]),
        Case("train: damaged latest checkpoint", lambda d: (_damage_checkpoint(copy_run(d)),
             ["train", *TINY, "--set", "steps=4", "--workdir", d / "run", "--no-progress"])[1], "ok",
             check=resumed_ok),
        Case("train: torn metrics.jsonl", lambda d: (copy_run(d).joinpath("metrics.jsonl").open("a").write('{"st'),
             ["train", *TINY, "--set", "steps=4", "--workdir", d / "run", "--no-progress"])[1], "ok"),
        Case("train: rerun a finished run", lambda d: (copy_run(d), ["train", *TINY, "--set", "steps=4",
             "--workdir", d / "run", "--no-progress"])[1], "ok",
             check=lambda d, r: None if "already trained to step 4" in r.stdout else f"wrong: {r.stdout[-200:]}"),
        # eval depth
        *[Case(f"eval depth: disparities {n}", ev_disp(a), "error", lambda d: [d / "pred.npy"])
          for n, a in (("all zero", np.zeros((2, 32, 96))), ("negative", -np.ones((2, 32, 96))),
                       ("nan", np.full((2, 32, 96), np.nan)), ("inf", np.full((2, 32, 96), np.inf)),
                       ("bool", np.ones((2, 32, 96), bool)), ("complex", np.ones((2, 32, 96), complex)),
                       ("2-D", np.ones((2, 32))), ("transposed", np.ones((2, 96, 32))), ("empty", np.ones((0, 32, 96))),
                       ("0-d", np.float32(1)), ("count", np.ones((3, 32, 96))))],
        Case("eval depth: pickled disparities", lambda d: ["eval", "depth", "--pred-disps",
             _npy(d, np.array([{"a": 1}], dtype=object)), "--gt", gt_file(d)], "error", lambda d: [d / "pred.npy"]),
        Case("eval depth: text as .npy", lambda d: (d.joinpath("pred.npy").write_text("1 2"),
             ["eval", "depth", "--pred-disps", d / "pred.npy", "--gt", gt_file(d)])[1], "error",
             lambda d: [d / "pred.npy"]),
        Case("eval depth: gt missing", lambda d: ["eval", "depth", "--pred-disps", _npy(d, np.ones((2, 32, 96))),
             "--gt", d / "none.npz"], "error", lambda d: [d / "none.npz"]),
        Case("eval depth: gt not an npz", lambda d: (d.joinpath("gt.npz").write_text("x"), ["eval", "depth",
             "--pred-disps", _npy(d, np.ones((2, 32, 96))), "--gt", d / "gt.npz"])[1], "error",
             lambda d: [d / "gt.npz"]),
        Case("eval depth: good disparities", lambda d: ["eval", "depth", "--pred-disps",
             _npy(d, np.full((2, 32, 96), 0.1)), "--gt", gt_file(d)], "ok",
             check=lambda d, r: None if "| 0.000 |" in r.stdout else f"wrong: {r.stdout[-300:]}"),
        Case("eval depth: --json under a file", lambda d: (d.joinpath("f").write_text("x"), ["eval", "depth",
             "--checkpoint", ckpt, "--drives", "1", "--frames", "3", "--json", d / "f" / "r.json",
             "--no-progress"])[1], "error", lambda d: [d / "f" / "r.json"],
             check=lambda d, r: None if "abs_rel" in r.stdout else "lost: the metrics were not printed"),
        Case("eval depth: checkpoint missing", lambda d: ["eval", "depth", "--checkpoint", d / "none"], "error",
             lambda d: ["--checkpoint", d / "none"]),
        Case("eval depth: not a checkpoint", lambda d: (d.joinpath("c", "5").mkdir(parents=True),
             ["eval", "depth", "--checkpoint", d / "c"])[1], "error", lambda d: [d / "c"]),
        # eval pose
        Case("eval pose: rotations x2", lambda d: ["eval", "pose", "--pred", damaged_poses(
             lambda T: T[:, :3, :3].__imul__(2))(d), "--gt", d / "gt.txt"], "error", lambda d: [d / "pred.txt"]),
        Case("eval pose: random 3x3", lambda d: ["eval", "pose", "--pred", damaged_poses(lambda T: T.__setitem__(
             (slice(None), slice(0, 3), slice(0, 3)), np.random.default_rng(0).normal(size=(3, 3))))(d), "--gt",
             d / "gt.txt"], "error", lambda d: [d / "pred.txt"]),
        Case("eval pose: nan", lambda d: ["eval", "pose", "--pred", damaged_poses(
             lambda T: T.__setitem__((4, 0, 3), np.nan))(d), "--gt", d / "gt.txt"], "error",
             lambda d: [d / "pred.txt"]),
        Case("eval pose: singular", lambda d: ["eval", "pose", "--pred", damaged_poses(lambda T: T.__setitem__(
             (4, slice(0, 3), slice(0, 3)), 0.0))(d), "--gt", d / "gt.txt"], "error", lambda d: [d / "pred.txt"]),
        Case("eval pose: count differs", lambda d: ["eval", "pose", "--pred", poses(d, gt_poses[:100]), "--gt",
             d / "gt.txt"], "error", lambda d: [d / "pred.txt", "--gt"]),
        Case("eval pose: malformed line", lambda d: (poses(d), d.joinpath("pred.txt").open("a").write("1 2 3\n"),
             ["eval", "pose", "--pred", d / "pred.txt", "--gt", d / "gt.txt"])[2], "error",
             lambda d: [d / "pred.txt"]),
        Case("eval pose: TUM against KITTI", lambda d: ["eval", "pose", "--pred", tum(d, "pred_tum.txt"), "--gt",
             (poses(d), d / "gt.txt")[1]], "error", lambda d: [d / "pred_tum.txt", "TUM"]),
        Case("eval pose: TUM bad quaternion", lambda d: ["eval", "pose", "--pred", tum(
             d, "pred_tum.txt", lambda L: L[:5] + [L[5].rsplit(" ", 1)[0] + " 3"] + L[6:]), "--gt", d / "gt_tum.txt"],
             "error", lambda d: [d / "pred_tum.txt", "quaternion"]),
        Case("eval pose: TUM timestamps far off", lambda d: ["eval", "pose", "--pred", tum(
             d, "pred_tum.txt", lambda L: [f"{float(x.split()[0]) + 0.05:.6f} " + x.split(" ", 1)[1] for x in L]),
             "--gt", d / "gt_tum.txt"], "error", lambda d: [d / "pred_tum.txt", "timestamp"]),
        Case("eval pose: --pred without --gt", lambda d: ["eval", "pose", "--pred", poses(d)], "error",
             lambda d: ["--gt"]),
        Case("eval pose: short trajectory", lambda d: ["eval", "pose", "--pred", poses(d, gt_poses[:40],
             "short.txt"), "--gt", _save_poses(d / "gt40.txt", gt_poses[:40])], "ok",
             check=lambda d, r: None if "at least 100 m" in r.stdout else "wrong: nan without a word"),
        # predict
        Case("predict: same names in two folders", make_clash, "error", lambda d: ["0001"], clash_check),
        Case("predict: input missing", lambda d: ["predict", d / "none.png", "--checkpoint", ckpt, "--out",
             d / "out", "--semantics", d], "error", lambda d: [d / "none.png"]),
        Case("predict: not an image", lambda d: (d.joinpath("x.txt").write_text("x"), ["predict", d / "x.txt",
             "--checkpoint", ckpt, "--out", d / "out", "--semantics", d])[1], "error", lambda d: [d / "x.txt"]),
        Case("predict: --out is a file", lambda d: (d.joinpath("o").write_text("x"), ["predict", raw_image(data),
             "--checkpoint", ckpt, "--out", d / "o", "--semantics", d])[1], "error", lambda d: [d / "o"]),
        Case("predict: no semantics for a dual encoder", lambda d: ["predict", raw_image(data), "--checkpoint",
             ckpt, "--out", d / "out"], "error", lambda d: ["--semantics"]),
        Case("predict: damaged latest checkpoint", lambda d: (_damage_checkpoint(copy_run(d)), shutil.copy(
             raw_image(data), d / "0001.png"), (d / "sem").mkdir(), cv2.imwrite(str(d / "sem" / "0001.png"),
             np.zeros((32, 96), np.uint8)), ["predict", d / "0001.png", "--checkpoint", d / "run", "--out",
                                              d / "out", "--semantics", d / "sem", "--no-progress"])[-1], "ok",
             check=lambda d, r: None if (d / "out" / "0001_depth.npy").is_file() else "wrong: no output"),
        # kitti tools
        Case("convert-labels: in place", labels_in_place, "error", lambda d: [d / "labels"], labels_kept),
        Case("convert-labels: into its input", lambda d: labels_in_place(d)[:-3] + ["--out", d / "labels" / "o",
             "--no-progress"], "error", lambda d: [d / "labels"], labels_kept),
        Case("convert-labels: not labelIds", lambda d: (d.joinpath("l").mkdir(), cv2.imwrite(str(d / "l" / "x.png"),
             np.array([[50]], np.uint8)), ["kitti", "convert-labels", "--input", d / "l", "--out", d / "o"])[-1],
             "error", lambda d: [d / "l" / "x.png"]),
        Case("export-gt: --out without .npz", lambda d: ["kitti", "export-gt", "--root", data, "--split",
             split / "test_files.txt", "--out", d / "mygt", "--no-progress"], "ok",
             check=lambda d, r: None if (d / "mygt.npz").is_file() and "mygt.npz" in r.stdout else "wrong: name"),
        Case("export-gt: empty scan", lambda d: (lambda root: (
             test_scan(root).write_bytes(b""),
             ["kitti", "export-gt", "--root", root, "--split", root / "splits" / "synthetic" / "test_files.txt",
              "--out", d / "gt.npz", "--no-progress"])[1])(copy_data(d)), "error", lambda d: [".bin"]),
        Case("help: no literal %%", lambda d: ["eval", "pose", "--help"], "ok",
             check=lambda d, r: "wrong: %% in help" if "%%" in r.stdout else None),
    ]
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workdir", default="runs/probe", help="scratch folder (emptied first; default: runs/probe)")
    p.add_argument("--json", help="write the cases and counts here")
    p.add_argument("--only", nargs="+", metavar="TEXT", help="run only the cases whose name contains one of these")
    args = p.parse_args()
    base = Path(args.workdir).resolve()
    shutil.rmtree(base, ignore_errors=True)
    base.mkdir(parents=True)
    t0 = time.perf_counter()
    export(base / "data", drives=2, frames=8, height=32, width=96, seed=0, show_progress=False)
    run = _run(["train", *TINY, "--set", "steps=4", "--set", "checkpoint_every=1", "--workdir", base / "trained",
                "--no-progress"])
    if run.returncode:
        print(run.stderr)
        return 2
    rows = []
    for i, case in enumerate(cases(base)):
        if args.only and not any(t in case.name for t in args.only):
            continue
        d = base / "cases" / f"{i:02d}"
        d.mkdir(parents=True)
        r = _run(case.argv(d))
        kind, detail = classify(case, d, r)
        rows.append({"case": case.name, "expect": case.expect, "rc": r.returncode, "outcome": kind, "detail": detail})
        print(f"{kind:9s} rc={r.returncode:<3d} {case.name}: {detail}", flush=True)
    counts = {k: sum(r["outcome"] == k for r in rows) for k in ("clear", "worked", "unclear", "traceback", "silent",
                                                                 "lost")}
    print(f"\n{len(rows)} cases in {time.perf_counter() - t0:.0f} s: " + ", ".join(f"{k} {v}" for k, v in counts.items()))
    if args.json:
        Path(args.json).write_text(json.dumps({"counts": counts, "cases": rows}, indent=2))
    return 0 if counts["clear"] + counts["worked"] == len(rows) else 1


if __name__ == "__main__":
    sys.exit(main())
