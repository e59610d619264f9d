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
import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Callable

import cv2
import numpy as np

from sdjax.data.kitti import KittiRaw, read_split
from sdjax.data.trajectory import read_poses, write_tum
from sdjax.data.synthetic.export import export

TINY = ["--config", "synthetic_small", "--set", "height=32", "--set", "width=96", "--set", "batch_size=2",
        "--set", "depth.width=0.125", "--set", "pose.width=0.125", "--set", "runtime.log_every=1",
        "--set", "data.train_drives=1", "--set", "data.frames_per_drive=6", "--set", "runtime.workers=1"]


@dataclass
class Case:
    name: str
    argv: Callable[[Path], list]  # the command, given a fresh case folder
    expect: str  # "error": must fail clearly; "ok": must work
    names: Callable[[Path], list] = field(default=lambda d: [])  # what the error must mention
    check: Callable[[Path, subprocess.CompletedProcess], str | None] = field(default=lambda d, r: None)
    # check returns None when all is well, "lost: ..." or "wrong: ..." otherwise
    signal: tuple | None = None  # (signal, text or seconds): sent at a printed line, or after a while
    code: int | None = None  # the exit status a signalled command must end with


def _run(argv, timeout=600, signal_at=None) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "sdjax", *map(str, argv)]
    if signal_at is None:
        return subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    sig, when = signal_at  # a line of text to wait for, or seconds
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen = []
    if isinstance(when, (int, float)):
        time.sleep(when)
        proc.send_signal(sig)
    else:
        for line in proc.stdout:
            seen.append(line)
            if when in line:
                proc.send_signal(sig)
                break
    out, err = proc.communicate(timeout=timeout)
    return subprocess.CompletedProcess(cmd, proc.returncode, "".join(seen) + out, err)


def classify(case: Case, d: Path, run: subprocess.CompletedProcess) -> tuple[str, str]:
    if "Traceback" in run.stderr:
        return "traceback", run.stderr.strip().splitlines()[-1][:160]
    verdict = case.check(d, run)
    if verdict and verdict.startswith("lost"):
        return "lost", verdict
    if case.code is not None:  # a signalled run: its own exit status, a clear last line
        last = (run.stderr.strip().splitlines() or [""])[-1]
        if run.returncode != case.code:
            return "unclear", f"exit {run.returncode}, expected {case.code}: {last[:140]}"
        return ("silent", verdict) if verdict else ("clear", last[:160])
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
                       ("seed=-1", "seed"), ("pose.width=nan", "pose_width"), ("width=100000", "width"),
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
             "--no-progress"])[1], "error", lambda d: ["--json", d / "f"]),  # refused before computing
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
        *second_round(base, copy_run, poses, gt_file, raw_image, data, ckpt),
        Case("help: no literal %%", lambda d: ["eval", "pose", "--help"], "ok",
             check=lambda d, r: "wrong: %% in help" if "%%" in r.stdout else None),
    ]
    return out


def second_round(base: Path, copy_run, poses, gt_file, raw_image, data: Path, ckpt: Path) -> list[Case]:
    """Issue 33's families: resumes of another config, outputs over user files or into
    inputs, degenerate pose files, flags that cannot act, config files that do not run,
    signals, paths of the wrong kind."""
    gt_poses = read_poses(resources.files("sdjax.data.trajectories") / "09.txt")[:130]
    train_tiny = lambda w, *extra: ["train", *TINY, "--set", "steps=4", *extra, "--workdir", w,  # noqa: E731
                                    "--no-progress"]

    def unchanged(path: Callable[[Path], Path], text: str):
        def check(d, r):
            p = path(d)
            return None if p.is_file() and p.read_text() == text else f"lost: {p} was replaced"
        return check

    def resumed_intact(d, r):
        run = d / "run"
        if (run / "checkpoints.damaged").exists():
            return "lost: good checkpoints moved aside as damaged"
        steps = lambda w: sorted(int(p.name) for p in (w / "checkpoints").iterdir() if p.name.isdigit())  # noqa: E731
        if steps(run) != steps(ckpt):
            return f"lost: checkpoints {steps(ckpt)} became {steps(run)}"
        return None

    def user_files(d, names, text="the user's"):
        for n in names:
            (d / n).parent.mkdir(parents=True, exist_ok=True)
            (d / n).write_text(text)
        return d

    def image_folder(d):
        (d / "in").mkdir()
        shutil.copy(raw_image(data), d / "in" / "a.png")
        (d / "in" / "a_depth.png").write_text("the user's")
        return d / "in"

    def config_file(d, text):
        (d / "c.py").write_text(text)
        return ["train", "--config", d / "c.py", "--workdir", d / "w"]

    def strict_json(d, r):
        try:
            json.loads((d / "r.json").read_text(), parse_constant=lambda t: (_ for _ in ()).throw(ValueError(t)))
        except (OSError, ValueError) as e:
            return f"wrong: not strict JSON ({e})"
        return None

    def resumes(d, r):
        again = _run(train_tiny(d / "w"))
        return None if again.returncode == 0 else f"lost: the workdir does not resume ({again.stderr[-200:]})"

    still = np.repeat(np.eye(4)[None], 20, axis=0)
    return [
        # lost
        Case("train: resume with another depth.width", lambda d: (copy_run(d), train_tiny(
             d / "run", "--set", "depth.width=0.25"))[1], "error", lambda d: ["depth.width"], resumed_intact),
        Case("train: resume with another data.frames_per_drive", lambda d: (copy_run(d), train_tiny(
             d / "run", "--set", "data.frames_per_drive=7"))[1], "error", lambda d: ["data.frames_per_drive"],
             resumed_intact),
        Case("predict: --out is the input folder", lambda d: ["predict", image_folder(d), "--checkpoint", ckpt,
             "--semantics", d / "in", "--out", d / "in", "--no-progress"], "error", lambda d: ["--out", "input"],
             unchanged(lambda d: d / "in" / "a_depth.png", "the user's")),
        Case("predict: --out holds a user's file of an output's name", lambda d: (image_folder(d), user_files(
             d, ["out/a_depth.png"]), ["predict", d / "in" / "a.png", "--checkpoint", ckpt, "--semantics", d / "in",
                                       "--out", d / "out", "--no-progress"])[-1], "error",
             lambda d: ["a_depth.png", "--force"], unchanged(lambda d: d / "out" / "a_depth.png", "the user's")),
        Case("demo: workdir of user files", lambda d: (user_files(d, ["w/report.md", "w/figures/loss.png"]),
             ["demo", "--workdir", d / "w", "--no-progress"])[1], "error", lambda d: ["report.md", "--force"],
             unchanged(lambda d: d / "w" / "report.md", "the user's")),
        Case("train: a user's metrics.jsonl", lambda d: (user_files(d, ["w/metrics.jsonl"]), train_tiny(d / "w"))[1],
             "error", lambda d: ["metrics.jsonl", "--force"], unchanged(lambda d: d / "w" / "metrics.jsonl", "the user's")),
        Case("export-gt: --out a user's file", lambda d: (user_files(d, ["gt.npz"]), ["kitti", "export-gt", "--root",
             data, "--split", data / "splits" / "synthetic" / "test_files.txt", "--out", d / "gt.npz",
             "--no-progress"])[1], "error", lambda d: [d / "gt.npz", "--force"],
             unchanged(lambda d: d / "gt.npz", "the user's")),
        Case("eval pose: --out holds a user's file", lambda d: (user_files(d, ["o/pred_pred.txt"]), ["eval", "pose",
             "--pred", poses(d), "--gt", d / "gt.txt", "--out", d / "o"])[1], "error",
             lambda d: ["pred_pred.txt", "--force"], unchanged(lambda d: d / "o" / "pred_pred.txt", "the user's")),
        Case("eval pose: --json a user's file", lambda d: (user_files(d, ["r.json"]), ["eval", "pose", "--pred",
             poses(d), "--gt", d / "gt.txt", "--json", d / "r.json"])[1], "error", lambda d: [d / "r.json", "--force"],
             unchanged(lambda d: d / "r.json", "the user's")),
        Case("synth export: into a folder with a user's splits/", lambda d: (user_files(d, ["x/splits/mine.txt"]),
             ["synth", "export", "--out", d / "x", "--drives", "1", "--frames", "3", "--height", "32", "--width",
              "96", "--no-lidar"])[1], "error", lambda d: ["splits", "--force"],
             unchanged(lambda d: d / "x" / "splits" / "mine.txt", "the user's")),
        Case("eval pose: --force replaces a user's --json", lambda d: (user_files(d, ["r.json"]), ["eval", "pose",
             "--pred", poses(d), "--gt", d / "gt.txt", "--json", d / "r.json", "--force"])[1], "ok", check=strict_json),
        # silently wrong
        *[Case(f"eval pose: {n} poses", lambda d, n=n: ["eval", "pose", "--pred", poses(d, gt_poses[:n]), "--gt",
               _save_poses(d / "gt.txt", gt_poses[:n])], "error", lambda d: [d / "pred.txt", "at least 5"])
          for n in (1, 2, 4)],
        Case("eval pose: ground truth standing still", lambda d: ["eval", "pose", "--pred", _save_poses(
             d / "pred.txt", gt_poses[:20]), "--gt", _save_poses(d / "gt.txt", still)], "error",
             lambda d: [d / "gt.txt", "does not move"]),
        Case("eval pose: --json of undefined t_err", lambda d: ["eval", "pose", "--pred", _save_poses(
             d / "p.txt", gt_poses[:40]), "--gt", _save_poses(d / "gt.txt", gt_poses[:40]), "--json", d / "r.json"],
             "ok", check=strict_json),
        Case("eval depth: --figure with --pred-disps", lambda d: ["eval", "depth", "--pred-disps",
             _npy(d, np.full((2, 32, 96), 0.1)), "--gt", gt_file(d), "--figure", d / "f.png"], "error",
             lambda d: ["--figure", "--pred-disps"]),
        Case("train: depth.num_classes=3 with 19-class maps", lambda d: train_tiny(d / "w", "--set",
             "depth.num_classes=3"), "error", lambda d: ["depth.num_classes"]),
        # tracebacks
        Case("train: --config with a syntax error", lambda d: config_file(d, "config = TrainConfig(\n"), "error",
             lambda d: [d / "c.py", "line 1", "syntax"]),
        Case("train: --config with a NameError", lambda d: config_file(d, "x = 1\nconfig = Foo()\n"), "error",
             lambda d: [d / "c.py", "line 2", "Foo"]),
        Case("train: --config with an unknown keyword", lambda d: config_file(
             d, "from sdjax.config import TrainConfig\nconfig = TrainConfig(stepz=3)\n"), "error",
             lambda d: [d / "c.py", "line 2", "stepz"]),
        Case("train: SIGINT before training starts", lambda d: train_tiny(d / "w"), "error", check=resumes,
             signal=(signal.SIGINT, "sdjax train: convolutions"), code=130),
        Case("train: SIGTERM before training starts", lambda d: train_tiny(d / "w"), "error", check=resumes,
             signal=(signal.SIGTERM, "sdjax train: convolutions"), code=143),
        *[Case(f"eval pose: {signal.Signals(sig).name} after {t:.0f} s", lambda d: ["eval", "pose", "--checkpoint",
               ckpt, "--frames", "40"], "error", signal=(sig, t), code=128 + sig)
          for sig, t in ((signal.SIGTERM, 2.0), (signal.SIGTERM, 15.0), (signal.SIGINT, 20.0))],
        Case("train: checkpoints is a file", lambda d: (user_files(d, ["w/checkpoints"]), train_tiny(d / "w"))[1],
             "error", lambda d: [d / "w" / "checkpoints", "is a file"]),
        Case("train: metrics.jsonl is a folder", lambda d: ((d / "w" / "metrics.jsonl").mkdir(parents=True),
             train_tiny(d / "w"))[1], "error", lambda d: [d / "w" / "metrics.jsonl", "is a folder"]),
        # unclear
        Case("eval pose: non-UTF-8 pose file", lambda d: ((d / "p.txt").write_bytes(b"1 0 \xff 0"), ["eval", "pose",
             "--pred", d / "p.txt", "--gt", poses(d)])[1], "error", lambda d: [d / "p.txt", "UTF-8"]),
        Case("eval depth: a map with no valid pixel", lambda d: (np.savez(d / "gt.npz", data=np.stack(
             [np.full((32, 96), 10.0), np.zeros((32, 96))]).astype(np.float32)), ["eval", "depth", "--pred-disps",
             _npy(d, np.full((2, 32, 96), 0.1)), "--gt", d / "gt.npz"])[1], "error",
             lambda d: ["--gt", d / "gt.npz", "image 1"]),
        Case("eval pose: --pred is a folder", lambda d: ((d / "p").mkdir(), ["eval", "pose", "--pred", d / "p",
             "--gt", poses(d)])[1], "error", lambda d: [d / "p", "is a folder"]),
        Case("train: workdir a dangling symlink", lambda d: (os.symlink(d / "nowhere", d / "w"), train_tiny(d / "w"))[1],
             "error", lambda d: [d / "w", "does not exist"]),
    ]


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--workdir", default="runs/probe", help="scratch folder (emptied first; default: runs/probe)")
    p.add_argument("--json", help="write the cases and counts here")
    p.add_argument("--only", nargs="+", action="extend", metavar="TEXT", help="run only the cases whose name contains one of these")
    args = p.parse_args()
    base = Path(args.workdir).resolve()
    shutil.rmtree(base, ignore_errors=True)
    base.mkdir(parents=True)
    t0 = time.perf_counter()
    export(base / "data", drives=2, frames=8, height=32, width=96, seed=0, show_progress=False)
    run = _run(["train", *TINY, "--set", "steps=4", "--set", "runtime.checkpoint_every=1", "--workdir", base / "trained",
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
        r = _run(case.argv(d), signal_at=case.signal)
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
