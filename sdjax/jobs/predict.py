"""``sdjax predict``: depth for images, folders of images, or videos, as ``.npy`` and PNG.

Each input frame is resized to the checkpoint's training resolution, its depth predicted
and resized back (through the disparity) to the frame's own size, then written as
``<out>/<name>_depth.npy`` (float32 metres, up to the unknown monocular scale) and
``<out>/<name>_depth.png`` (magma on disparity, scaled to its 95th percentile, as
Monodepth2's ``test_simple.py``). Video frames are named ``<video>_<%06d>``.

The dual-encoder model needs a semantic map per frame: ``semantics`` is a folder holding
a trainId PNG with each image's file name (for a video: ``%06d.png`` per frame index).

With ``poses``, the frames are one sequence (a video, a folder of frames in name order, or
image files in the order given) and the pose network is chained over consecutive frames,
as ``eval pose`` does: ``<out>/trajectory.txt`` (KITTI's 12 columns, ``T_w_c`` of each
frame, the first the identity), ``<out>/trajectory_tum.txt`` (TUM, a timestamp of 0.1 s per
frame, KITTI's 10 Hz, as ``eval pose --out`` writes) and a top view, ``<out>/trajectory.png``. The translations are in the pose
network's own scale (a monocular network's: ``eval pose --pred`` aligns them to ground
truth by a similarity, as the paper's protocol does).

With ``pointcloud``, each frame's depth also becomes ``<out>/<name>_points.ply``: every
pixel's 3D point in the camera frame, coloured by the frame (``sdjax.data.pointcloud``),
through ``intrinsics`` (``[3, 3]`` for the input frames' size: from a KITTI calibration
file or given) or, when none are given, ``default_intrinsics``; the header comments say
which, and that the depth is the network's own scale.

A video input also becomes ``<out>/<video>_depth.mp4``: each frame beside its depth (magma,
as the PNGs), at the video's frame rate; with ``video_out``, the image inputs too, in the
order given, as ``<out>/depth.mp4`` at 10 frames per second (KITTI's rate), each frame
resized to the first's size.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterator

import cv2
import numpy as np
from tqdm.auto import tqdm

from sdjax.data.errors import DataError
from sdjax.data.io import read_image, read_labels, resize_image, resize_labels
from sdjax.data.pointcloud import check_intrinsics, default_intrinsics, point_cloud, write_ply
from sdjax.data.trajectory import write_kitti, write_tum
from sdjax.errors import ArgumentError
from sdjax.outputs import Outputs
from sdjax.evaluation.depth import resize_to
from sdjax.evaluation.figures import trajectory_plot
from sdjax.evaluation.pose import chain
from sdjax.models import predict_depths, predict_pair_poses
from sdjax.train.checkpoint import load_trained
from sdjax.visual import depth_colour, write_rgb

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
VIDEO_SUFFIXES = (".mp4", ".avi", ".mov", ".mkv", ".webm")
#: The largest frame predict reads (an 18000 x 6000 image would need ~9 GB on the way).
MAX_PIXELS = 40_000_000
#: The side-by-side video of the image inputs (``video_out``) and its frame rate.
IMAGES_VIDEO, IMAGES_FPS = "depth.mp4", 10.0
#: What ``poses=True`` writes besides the depth maps.
TRAJECTORY_FILES = ("trajectory.txt", "trajectory_tum.txt", "trajectory.png")


def _frames(inputs) -> Iterator[tuple[str, Path, int | None]]:
    """``(name, file, frame index or None)`` for every frame of the inputs."""
    for item in map(Path, inputs):
        if item.is_dir():
            files = sorted(p for p in item.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not files:
                raise DataError(item, f"no images ({', '.join(IMAGE_SUFFIXES)}) in this folder")
            for p in files:
                yield p.stem, p, None
        elif item.suffix.lower() in VIDEO_SUFFIXES:
            if not item.is_file():
                raise DataError(item, "video not found")
            cap = cv2.VideoCapture(str(item))
            count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
            cap.release()
            if count <= 0:
                raise DataError(item, "not a readable video (no frames)")
            for i in range(count):
                yield f"{item.stem}_{i:06d}", item, i
        elif item.is_file() and item.suffix.lower() in IMAGE_SUFFIXES:
            yield item.stem, item, None
        elif not item.exists():
            raise DataError(item, "input not found")
        else:
            raise DataError(item, f"not an image ({', '.join(IMAGE_SUFFIXES)}), a video "
                                  f"({', '.join(VIDEO_SUFFIXES)}) or a folder of images")


def _check_unique_names(frames) -> None:
    """Two inputs that would write the same output file (same stem in two folders) are
    refused before anything is computed: one would silently overwrite the other."""
    seen: dict[str, Path] = {}
    for name, path, index in frames:
        where = path if index is None else Path(f"{path}#{index}")
        if name in seen and seen[name] != where:
            raise ArgumentError(f"{{inputs:name}}: {seen[name]} and {where} would both write {name}_depth.npy; "
                                "predict them into separate output folders, or rename one", inputs=None)
        seen[name] = where


class _Video:
    def __init__(self):
        self.path, self.cap, self.next = None, None, 0

    def read(self, path: Path, index: int) -> np.ndarray:
        if self.path != path or index != self.next:
            if self.cap is not None:
                self.cap.release()
            self.cap, self.path = cv2.VideoCapture(str(path)), path
            self.cap.set(cv2.CAP_PROP_POS_FRAMES, index)
        ok, frame = self.cap.read()
        if not ok:
            raise DataError(path, f"could not decode frame {index}")
        self.next = index + 1
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB).astype(np.float32) / 255.0


def predict_files(checkpoint, inputs, out, *, semantics=None, batch_size: int = 4, poses: bool = False,
                  pointcloud: bool = False, intrinsics=None, intrinsics_source: str = "given",
                  video_out: bool = False, show_progress: bool = True, force: bool = False) -> list[Path]:
    """Writes the depth of every input frame under ``out``; returns the ``.npy`` paths
    (and, with ``poses``, the trajectory's files after them).

    Args:
      checkpoint: a training workdir or its ``checkpoints/`` folder.
      inputs: image files, folders of images, or videos.
      out: the output folder.
      semantics: a folder of trainId PNGs named like the images (dual-encoder models).
      batch_size: images per network call.
      poses: also chain the pose network over the frames, one sequence of at least 3
        (the module's docstring says what is written).
      pointcloud: also write a coloured PLY point cloud per frame.
      intrinsics: ``[3, 3]`` K of the input frames for the point clouds (default:
        ``default_intrinsics`` of each frame's size); ``intrinsics_source`` says where it
        came from, in the files' header.
      video_out: also write the image inputs as one side-by-side video (videos always are).
      force: replace files under ``out`` that sdjax did not write. Never allowed, whatever
        ``force``: ``out`` an input folder (``sdjax.outputs``). Both are checked before
        anything is predicted.
    """
    frames = list(_frames(inputs))
    _check_unique_names(frames)
    if poses:
        _check_sequence(inputs, frames)
    if intrinsics is not None:
        if not pointcloud:
            raise ArgumentError("{intrinsics:name}: used only for point clouds; add --pointcloud or drop them",
                                intrinsics=None)
        intrinsics = check_intrinsics(intrinsics, name="intrinsics")  # before anything is computed
    # Never into an input folder (a folder given or one inside it, the folder of an image or
    # video given, the semantic maps): outputs there would be read back as inputs, or replace them.
    outputs = Outputs(out, arg="out", command="predict", force=force, inputs=[*inputs, semantics])
    exts = (".npy", ".png") + ((".ply",) if pointcloud else ())
    videos = _videos(frames, video_out)
    outputs.claim([_output(name, ext) for name, _, _ in frames for ext in exts] + sorted(set(videos.values()))
                  + (list(TRAJECTORY_FILES) if poses else []))
    model, params, config, _ = load_trained(checkpoint)
    needs_semantics = config.depth.semantic_encoder
    if semantics is not None and not needs_semantics:
        raise ArgumentError("{semantics:name}: this model has no semantic encoder (trained with "
                            "depth.semantic_encoder=false or map-free), so the maps would not be used; drop it",
                            semantics=semantics)
    if needs_semantics and semantics is None:
        raise ArgumentError("{checkpoint}: this model has a semantic encoder and needs a semantic map per image: "
                            "pass {semantics:name} DIR (a trainId PNG per image, same file name; for a video "
                            "%06d.png per frame), or use a checkpoint trained with depth.semantic_encoder=false",
                            checkpoint=checkpoint, semantics=None)
    out = Path(out)
    video = _Video()
    written, sequence, writers = [], [], {}
    bar = tqdm(total=len(frames), desc="predict", unit="image", disable=not show_progress)
    for start in range(0, len(frames), batch_size):
        chunk = frames[start : start + batch_size]
        images, labels, sizes, originals = [], [], [], []
        for name, path, index in chunk:
            image = read_image(path) if index is None else video.read(path, index)
            originals.append(image)
            if image.shape[0] * image.shape[1] > MAX_PIXELS:
                raise DataError(path, f"{image.shape[0]} x {image.shape[1]} pixels is more than sdjax predict "
                                      f"handles ({MAX_PIXELS // 10**6} megapixels); downscale it first")
            sizes.append(image.shape[:2])
            images.append(resize_image(image, config.height, config.width))
            if needs_semantics:
                sem_path = Path(semantics) / (f"{index:06d}.png" if index is not None else f"{path.stem}.png")
                labels.append(resize_labels(read_labels(sem_path, image.shape[:2]), config.height, config.width))
        depth = predict_depths(model, params, np.stack(images), np.stack(labels) if labels else None,
                               batch_size=batch_size)
        if poses:
            sequence.extend(images)
        for k, ((name, path, index), d, size) in enumerate(zip(chunk, depth, sizes)):
            d = resize_to(d, size).astype(np.float32)
            np.save(out / f"{name}_depth.npy", d)
            colour = depth_colour(d)
            write_rgb(out / f"{name}_depth.png", colour)
            if (path, index is not None) in videos:
                _write_frame(writers, out / videos[path, index is not None], path, index, originals[k], colour)
            written.append(out / f"{name}_depth.npy")
            if pointcloud:
                K = intrinsics if intrinsics is not None else default_intrinsics(*size)
                source = intrinsics_source if intrinsics is not None else (
                    f"default: fx = fy = 0.58 x width, principal point at the centre, for {size[1]}x{size[0]}")
                points, colours = point_cloud(d, originals[k], K)
                write_ply(out / _output(name, ".ply"), points, colours, comments=[
                    "sdjax predict: camera frame (x right, y down, z forward), pixel centres at integers",
                    "depth scale: the network's own (monocular, up to an unknown global factor)",
                    f"intrinsics: {source}: fx {K[0, 0]:.6g} fy {K[1, 1]:.6g} cx {K[0, 2]:.6g} cy {K[1, 2]:.6g}"])
        outputs.record(*(_output(name, ext) for name, _, _ in chunk for ext in exts))
        bar.update(len(chunk))
    bar.close()
    for writer, _, _ in writers.values():
        writer.release()
    outputs.record(*sorted({name for name in videos.values() if (out / name).exists()}))
    written += [out / name for name in sorted(set(videos.values()))]
    if poses:
        T_w_c = chain(predict_pair_poses(model, params, np.stack(sequence), batch_size=8))
        written += [write_kitti(out / "trajectory.txt", T_w_c),
                    write_tum(out / "trajectory_tum.txt", T_w_c),
                    trajectory_plot(out / "trajectory.png", {"sdjax (the pose network's scale)": T_w_c},
                                    title=f"{len(T_w_c)} frames, chained")]
        outputs.record(*TRAJECTORY_FILES)
    return written


def _videos(frames, video_out: bool) -> dict:
    """``(input path, is a video) -> the side-by-side video it goes into``."""
    videos = {}
    for name, path, index in frames:
        if index is not None:
            videos[path, True] = f"{path.stem}_depth.mp4"
        elif video_out:
            videos[path, False] = IMAGES_VIDEO
    return videos


def _write_frame(writers: dict, target: Path, path: Path, index, image: np.ndarray, colour: np.ndarray) -> None:
    """Appends ``image | colour`` to the video ``target`` (opened on its first frame)."""
    if target not in writers:
        fps = IMAGES_FPS
        if index is not None:
            cap = cv2.VideoCapture(str(path))
            fps = cap.get(cv2.CAP_PROP_FPS) or IMAGES_FPS
            cap.release()
        h, w = image.shape[:2]
        writer = cv2.VideoWriter(str(target), cv2.VideoWriter_fourcc(*"mp4v"), fps, (2 * w, h))
        if not writer.isOpened():
            raise OSError(f"{target}: OpenCV could not open an mp4 writer (mp4v) here")
        writers[target] = (writer, h, w)
    writer, h, w = writers[target]
    if image.shape[:2] != (h, w):
        image, colour = resize_image(image, h, w), cv2.resize(colour, (w, h), interpolation=cv2.INTER_NEAREST)
    frame = np.concatenate([(np.clip(image, 0, 1) * 255).round().astype(np.uint8), colour], axis=1)
    writer.write(cv2.cvtColor(frame, cv2.COLOR_RGB2BGR))


def _output(name: str, ext: str) -> str:
    return f"{name}_points.ply" if ext == ".ply" else f"{name}_depth{ext}"


def _check_sequence(inputs, frames) -> None:
    """``poses`` needs one sequence: a video, a folder, or image files, of >= 3 frames."""
    kinds = [Path(i).is_dir() or Path(i).suffix.lower() in VIDEO_SUFFIXES for i in inputs]
    if len(inputs) > 1 and any(kinds):
        raise ArgumentError("{inputs:name}: --poses chains one sequence: one video, one folder of frames, or image "
                            f"files in order; got {len(inputs)} inputs", inputs=None)
    if len(frames) < 3:
        raise ArgumentError(f"{{inputs:name}}: --poses needs a sequence of at least 3 frames (the pose network sees "
                            f"three at a time); got {len(frames)}", inputs=None)
