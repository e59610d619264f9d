"""The two sources of training snippets: the synthetic world and KITTI on disk.

Both serve ``batch(step, batch_size)``: the snippets ``sdjax.data.stream`` picks for the
step, each augmented with draws from ``(seed, step, slot)`` (``sdjax.data.augment``),
decoded in parallel. ``make_source(config)`` builds the one a ``TrainConfig`` asks for.
"""

from __future__ import annotations

import concurrent.futures as cf
import threading
import warnings

import numpy as np
from tqdm.auto import tqdm

from sdjax.data.augment import augment
from sdjax.data.errors import DataError
from sdjax.data.io import read_image, read_labels, resize_image, resize_labels
from sdjax.data.kitti.layout import open_layout
from sdjax.data.kitti.splits import read_split, read_static_frames, snippet_index
from sdjax.data.stream import sample_indices
from sdjax.data.synthetic.dataset import SplitSpec, make_split
from sdjax.geometry import scale_intrinsics
from sdjax.semantics import IGNORE


class _Source:
    """What both sources share: seeded batches of augmented snippets, decoded in parallel."""

    seed: int
    flip: bool
    jitter: bool
    workers: int
    turn_degrees: float = 0.0
    turn_ramp: int = 0

    def __len__(self) -> int:
        raise NotImplementedError

    def snippet(self, index: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(images [3, H, W, 3], semantics [3, H, W], K [3, 3])`` of one snippet."""
        raise NotImplementedError

    def _load(self, index: int):
        return self.snippet(index)

    def batch(self, step: int, batch_size: int, *, rows: tuple[int, int] | None = None) -> dict:
        """The batch of ``step`` (see the module docstring); with ``rows=(lo, hi)`` only those
        rows of it (what one process of a multi-host run loads)."""
        picks = sample_indices(self.seed, step, batch_size, len(self))
        slots = range(*(rows or (0, batch_size)))
        if self.workers > 1 and len(slots) > 1:
            loaded = list(self._pool().map(lambda s: self._load(int(picks[s])), slots))
        else:
            loaded = [self._load(int(picks[s])) for s in slots]
        out = []
        turn = self.turn_degrees * (min(1.0, step / self.turn_ramp) if self.turn_ramp else 1.0)
        for s, (images, semantics, K) in zip(slots, loaded):
            rng = np.random.default_rng([self.seed, step, s, 1])
            out.append(augment(images, semantics, K, rng, flip=self.flip, jitter=self.jitter,
                               turn_degrees=turn))
        return {k: np.stack([o[k] for o in out]).astype(np.int32 if k == "semantics" else np.float32)
                for k in out[0]}

    def _pool(self) -> cf.ThreadPoolExecutor:
        if getattr(self, "_executor", None) is None:
            self._executor = cf.ThreadPoolExecutor(self.workers, thread_name_prefix="sdjax-decode")
        return self._executor

    def close(self) -> None:
        if getattr(self, "_executor", None) is not None:
            self._executor.shutdown(wait=False, cancel_futures=True)
            self._executor = None


class SyntheticSource(_Source):
    """Pre-renders the training drives of the synthetic world and serves batches."""

    def __init__(self, *, seed: int, drives: int, frames: int, height: int, width: int, semantic_noise: float,
                 split: str = "train", motion: str = "procedural", flip: bool = True, jitter: bool = True,
                 turn_degrees: float = 0.0, turn_ramp: int = 0, show_progress: bool = False):
        self.seed, self.flip, self.jitter, self.workers = seed, flip, jitter, 1
        self.turn_degrees, self.turn_ramp = float(turn_degrees), int(turn_ramp)
        spec = SplitSpec(drives=drives, length=frames, height=height, width=width)
        self.drives = make_split(split, spec, motion=motion, semantic_noise=semantic_noise)
        frames_all = [[d.frame(i) for i in tqdm(range(d.length), desc=f"render {split} drive {k + 1}/{drives}",
                                                 leave=False, disable=not show_progress)]
                      for k, d in enumerate(self.drives)]
        self.images = np.stack([[f["rgb"] for f in fs] for fs in frames_all])
        self.semantics = np.stack([[f["semantics"] for f in fs] for fs in frames_all]).astype(np.int32)
        self.K = np.asarray(self.drives[0].K, np.float32)
        self.index = [(d, j) for d in range(drives) for j in range(frames - 2)]

    def __len__(self) -> int:
        return len(self.index)

    def snippet(self, index: int):
        d, j = self.index[index]
        return self.images[d, j : j + 3], self.semantics[d, j : j + 3], self.K


class KittiSource(_Source):
    """Snippets of a KITTI split on disk (raw or odometry layout), resized to ``height x width``.

    Images are resized with area interpolation, label maps with nearest-neighbour (OpenCV's
    exact, pixel-centred variant), and K is scaled with ``scale_intrinsics`` (pixel centres
    at integers). Lines whose neighbours ``frame -+ 1`` are not on disk are dropped
    (counted in ``dropped``); at construction every remaining snippet's image (and semantic
    map, when ``semantics``) is checked to exist, so a run fails at start naming the first
    missing file. With ``on_error="skip"`` unreadable snippets are instead skipped, counted
    in ``skipped`` (split line -> reason) and replaced by the next snippet of the epoch.

    Args:
      root: the dataset folder.
      layout: ``"raw"`` or ``"odometry"``.
      split: a split name in the package, a split folder, or a split file.
      part: which file of a split folder: ``train``, ``val``, ``test`` ...
      height, width: training resolution.
      seed: shuffling and augmentation seed.
      semantics: read the precomputed label maps (else all pixels are ``IGNORE``).
      semantic_pattern: where they are, relative to a drive folder (layout default if None).
      exclude_static: drop SfMLearner's static frames as well.
      flip, jitter: Monodepth2's augmentations.
      turn_degrees, turn_ramp: sdjax's turn augmentation (``augment``; 0 = off) and the steps
        over which its largest yaw rate grows from 0.
      workers: decoding threads (OpenCV releases the GIL).
      on_error: ``"raise"`` or ``"skip"``.
    """

    def __init__(self, root, *, layout: str = "raw", split="eigen_zhou", part: str = "train", height: int, width: int,
                 seed: int = 0, semantics: bool = True, semantic_pattern: str | None = None,
                 exclude_static: bool = False, flip: bool = True, jitter: bool = True, turn_degrees: float = 0.0,
                 turn_ramp: int = 0, workers: int = 4, on_error: str = "raise"):
        if on_error not in ("raise", "skip"):
            raise ValueError(f"KittiSource: on_error must be 'raise' or 'skip', got {on_error!r}")
        self.seed, self.flip, self.jitter, self.workers = seed, flip, jitter, max(1, int(workers))
        self.turn_degrees, self.turn_ramp = float(turn_degrees), int(turn_ramp)
        self.height, self.width, self.semantics, self.on_error = height, width, semantics, on_error
        self.layout = open_layout(root, layout, semantic_pattern=semantic_pattern or None)
        lines = read_split(split, part)
        exclude = read_static_frames() if exclude_static else frozenset()
        kept, self.dropped = snippet_index(lines, self.layout.frames, exclude=exclude)
        if self.dropped:
            warnings.warn(f"{len(self.dropped)} of {len(lines)} split lines dropped: frame -1 or +1 is not on disk "
                          f"(first: {self.dropped[0].where})", stacklevel=2)
        self.skipped: dict[str, str] = {}  # "split_file:line" -> why
        self._lock = threading.Lock()
        self._K: dict = {}
        self._native: dict = {}  # (folder, side) -> (size, path) of the first frame read
        self.lines = []
        for line in kept:
            problem = self._missing(line)
            if problem is None:
                self.lines.append(line)
            elif on_error == "raise":
                raise problem
            else:
                self._skip(line.where, str(problem))
        if not self.lines:
            raise DataError(lines[0].source, f"no usable snippets under {root} ({len(lines)} lines, "
                                             f"{len(self.dropped)} without both neighbours, {len(self.skipped)} skipped)")

    def _missing(self, line) -> DataError | None:
        for f in (line.frame - 1, line.frame, line.frame + 1):
            path = self.layout.image_path(line.folder, f, line.side)
            if f not in self.layout.frames(line.folder, line.side):
                return DataError(path, f"image of split line {line.where} ({line.folder} {f} {line.side}) not found")
        if self.semantics:
            for f in (line.frame - 1, line.frame, line.frame + 1):
                path = self.layout.semantic_path(line.folder, f, line.side)
                if not path.is_file():
                    return DataError(path, f"semantic map of split line {line.where} not found (pattern "
                                           f"{self.layout.semantic_pattern!r}); precompute the segmentation "
                                           "(docs/kitti.md: 'Semantic maps') or train without semantics")
        return None

    def _skip(self, where: str, reason: str) -> None:
        with self._lock:
            if where not in self.skipped:
                self.skipped[where] = reason
                warnings.warn(f"skipping an unreadable snippet: {reason}", stacklevel=3)

    def __len__(self) -> int:
        return len(self.lines)

    def _intrinsics(self, line, native: tuple[int, int], path) -> np.ndarray:
        """K at the training size for an image of size ``native`` (checked against the
        calibration's image size, where the calibration states one)."""
        key = (line.folder, line.side, native)
        if key not in self._K:
            calib = self.layout.calibration(line.folder, line.side)
            if calib.image_size is not None and tuple(calib.image_size) != tuple(native):
                raise DataError(path, f"image is {native[0]} x {native[1]} but its calibration is for "
                                f"{calib.image_size[0]} x {calib.image_size[1]} (S_rect): K would be wrong")
            K = calib.K
            h, w = native
            self._K[key] = np.asarray(scale_intrinsics(K, self.width / w, self.height / h), np.float32)
        first = self._native.setdefault(key[:2], (native, path))
        if first[0] != native:  # the odometry calibration states no size: frames of a drive must agree
            raise DataError(path, f"image is {native[0]} x {native[1]} but {first[1]} of the same drive is "
                                  f"{first[0][0]} x {first[0][1]}: one calibration cannot fit both")
        return self._K[key]

    def snippet(self, index: int):
        line = self.lines[index]
        images, labels = [], []
        for f in (line.frame - 1, line.frame, line.frame + 1):
            path = self.layout.image_path(line.folder, f, line.side)
            image = read_image(path)
            native = image.shape[:2]
            K = self._intrinsics(line, native, path)  # every frame's size is checked
            images.append(resize_image(image, self.height, self.width))
            if self.semantics:
                lab = read_labels(self.layout.semantic_path(line.folder, f, line.side), native)
                labels.append(resize_labels(lab, self.height, self.width))
            else:
                labels.append(np.full((self.height, self.width), IGNORE, np.int32))
        return np.stack(images), np.stack(labels), K

    def _load(self, index: int):
        if self.on_error == "raise":
            return self.snippet(index)
        for attempt in range(len(self)):
            i = (index + attempt) % len(self)
            try:
                return self.snippet(i)
            except DataError as e:
                self._skip(self.lines[i].where, str(e))
        raise DataError(self.layout.root, f"every one of the {len(self)} snippets is unreadable")


def needs_semantics(config) -> bool:
    """Whether a run reads semantic maps: the semantic encoder, L_ss, L_road or the mask M."""
    loss = config.loss
    return bool(config.depth.semantic_encoder or {"ss", "road"} & set(loss.terms) or
                (loss.semantic_mask and {"img", "3d"} & set(loss.terms)))


def make_source(config, *, show_progress: bool = False):
    """The training source a ``TrainConfig`` asks for."""
    d = config.data
    if d.source == "kitti":
        if not d.root:
            raise ValueError("config data.root: the KITTI source needs the dataset folder, e.g. "
                             "data.root=/path/to/kitti_raw")
        return KittiSource(d.root, layout=d.layout, split=d.split, part="train", height=config.height,
                           width=config.width, seed=config.seed, semantics=needs_semantics(config),
                           semantic_pattern=d.semantic_pattern or None, exclude_static=d.exclude_static,
                           flip=d.flip, jitter=d.color_jitter, turn_degrees=d.turn_degrees,
                           turn_ramp=d.turn_ramp, workers=config.runtime.workers, on_error=d.on_error)
    return SyntheticSource(seed=config.seed, drives=d.train_drives, frames=d.frames_per_drive, height=config.height,
                           width=config.width, semantic_noise=d.semantic_noise, motion=d.motion, flip=d.flip,
                           jitter=d.color_jitter, turn_degrees=d.turn_degrees, turn_ramp=d.turn_ramp,
                           show_progress=show_progress)
