"""Training configuration: a frozen dataclass tree, loaded from ``sdjax/configs``.

A config file is a Python file that defines ``config`` (a ``TrainConfig``); variants
import a base config and ``dataclasses.replace`` a few fields.

A config is two things: what the run is (the networks, the loss, the data, the optimizer,
the seed: ``identity``, which must match to resume a run) and how it runs
(``TrainConfig.runtime``: kernels, threads, log and checkpoint cadence, which may differ
on every resume). ``steps`` is how far it goes: a run may be extended. An override ``key=value``
(``load_config``'s ``assignments``, the CLI's ``--set``) changes any field, nested ones with dots (``depth.width=0.5``,
``loss.terms=img,smooth``); values are parsed with the field's type, and an unknown
key or a bad value is an error that names the key, before anything compiles.
"""

from __future__ import annotations

import dataclasses
import math
import importlib.util
import traceback
import typing
from pathlib import Path

from sdjax.losses import native
from sdjax.losses.objective import ObjectiveConfig
from sdjax.models.depth_net import MIN_SIZE, DepthNetConfig
from sdjax.models.layers import IMPLS
from sdjax.models.pose_net import PoseNetConfig
from sdjax.semantics import NUM_CLASSES

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
#: The values of ``data.semantics``.
SEMANTICS = ("maps", "none")
#: The largest training image side (KITTI is 375 x 1242; beyond this a typo, not a run).
MAX_SIZE = 4096


@dataclasses.dataclass(frozen=True)
class DataConfig:
    """Where the training snippets come from."""

    # "synthetic" (the built-in world) or "kitti" (KITTI on disk, see docs/kitti.md).
    source: str = "synthetic"
    # Synthetic world: number of training drives, frames per drive, label-noise strength.
    train_drives: int = 4
    frames_per_drive: int = 24
    semantic_noise: float = 0.5
    # Synthetic world: how its drives move. "procedural": the world's own gentle curves at
    # about 1 m/frame; "kitti": each drive follows a segment of a real KITTI odometry
    # trajectory (training drives 00-08, held-out drives 09 and 10), stops and turns included.
    motion: str = "procedural"
    # KITTI: the dataset folder, its layout ("raw": <date>/<drive>_sync/...; "odometry":
    # sequences/NN/...), and the split: a name in the package (eigen_zhou, odom, ...), a
    # split folder or a split file; its train_files.txt is used.
    root: str = ""
    layout: str = "raw"
    split: str = "eigen_zhou"
    # Where the precomputed semantic maps are, relative to a drive folder, with {camera}
    # and {frame}; "" = semantic_02/data/{frame:010d}.png (raw), semantic_2/{frame:06d}.png
    # (odometry).
    semantic_pattern: str = ""
    # Also drop SfMLearner's static frames (eigen_zhou already excludes them).
    exclude_static: bool = False
    # Monodepth2's augmentation, each with probability 1/2 per snippet: horizontal flip
    # (images, semantics and K), colour jitter of the network inputs.
    flip: bool = True
    color_jitter: bool = True
    # sdjax's turn augmentation (not the paper's; sdjax.data.augment.turn_snippet): with
    # probability 1/2 a snippet is re-imaged by a camera that yaws up to this many degrees
    # per frame more (uniform, either way) about its own centre; 0 = off.
    turn_degrees: float = 0.0
    # ... reached over this many steps: the largest turn grows linearly from 0 (0 = from
    # the first step).
    turn_ramp: int = 0
    # "raise": stop at the first unreadable file; "skip": skip such snippets, count them
    # and report the count at the end of the run.
    on_error: str = "raise"
    # "maps": precomputed semantic maps are read (the paper); "none": there are none (no
    # segmentation model at hand), so the semantic encoder, the mismatch mask M, L_ss and
    # L_road are all turned off, consistently (TrainConfig does it and train() says so).
    semantics: str = "maps"

    def __post_init__(self):
        if self.source not in ("synthetic", "kitti"):
            raise ValueError(f"config data.source: expected 'synthetic' or 'kitti', got {self.source!r}")
        if self.motion not in ("procedural", "kitti"):
            raise ValueError(f"config data.motion: expected 'procedural' or 'kitti', got {self.motion!r}")
        for name in ("train_drives", "frames_per_drive"):
            if getattr(self, name) < (3 if name == "frames_per_drive" else 1):
                raise ValueError(f"config data.{name}: too small, got {getattr(self, name)}")
        if not (self.semantic_noise >= 0 and math.isfinite(self.semantic_noise)):
            raise ValueError(f"config data.semantic_noise: must be a finite number >= 0, got {self.semantic_noise}")
        if self.layout not in ("raw", "odometry"):
            raise ValueError(f"config data.layout: expected 'raw' or 'odometry', got {self.layout!r}")
        if not (0 <= self.turn_degrees <= 30 and math.isfinite(self.turn_degrees)):
            raise ValueError(f"config data.turn_degrees: must be a number of degrees per frame in [0, 30], "
                             f"got {self.turn_degrees}")
        if not (isinstance(self.turn_ramp, int) and self.turn_ramp >= 0):
            raise ValueError(f"config data.turn_ramp: must be a whole number of steps >= 0, got {self.turn_ramp!r}")
        if self.on_error not in ("raise", "skip"):
            raise ValueError(f"config data.on_error: expected 'raise' or 'skip', got {self.on_error!r}")
        if self.semantics not in SEMANTICS:
            raise ValueError(f"config data.semantics: expected one of {SEMANTICS}, got {self.semantics!r}")


@dataclasses.dataclass(frozen=True)
class RuntimeConfig:
    """How a run executes, not what it learns: each field may change when a run resumes
    (``--set runtime.conv_impl=xla``), and the resumed run continues the same training to
    float rounding."""

    # How convolutions are computed (sdjax.models.DepthNet's conv_impl): "auto" (oneDNN
    # on one CPU device where it loads, else sdjax's XLA:CPU layers; Flax's elsewhere),
    # "onednn", "fast" or "xla".
    conv_impl: str = "auto"
    # How the smoothed L_ss distance is computed: "auto" (a C++ kernel on a one-device CPU
    # backend where it builds, else XLA), "native" (the kernel, sdjax.losses.native) or
    # "xla" (any backend).
    ss_impl: str = "auto"
    # Decoding threads and batches loaded ahead of the step.
    workers: int = 4
    prefetch: int = 2
    # Save a checkpoint every this many steps (and at the end), keep the last this many.
    checkpoint_every: int = 5_000
    keep_checkpoints: int = 3
    # Log metrics every this many steps; write a depth picture every this many.
    log_every: int = 100
    image_every: int = 5_000

    def __post_init__(self):
        if self.conv_impl not in IMPLS:
            raise ValueError(f"config runtime.conv_impl: expected one of {IMPLS}, got {self.conv_impl!r}")
        if self.ss_impl not in native.IMPLS:
            raise ValueError(f"config runtime.ss_impl: expected one of {native.IMPLS}, got {self.ss_impl!r}")
        for name in ("workers", "prefetch", "checkpoint_every", "keep_checkpoints", "log_every", "image_every"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"config runtime.{name}: must be a positive integer, got {value!r}")


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Everything a training run needs; the defaults are the paper's where it gives them."""

    # Optimisation steps.
    steps: int = 200_000
    # Snippets per step (the paper: 4), split over all devices.
    batch_size: int = 4
    # Training resolution (the paper: 256 x 832).
    height: int = 256
    width: int = 832
    # Seed of parameters, data order and the auto-mask noise.
    seed: int = 0
    # Adam (the paper: lr 2e-4, beta1 0.9, beta2 0.99; its epsilon, which the paper does
    # not give, is the common 1e-8), and the schedule: "constant" or "cosine" (decay to 0
    # over the run).
    lr: float = 2e-4
    b1: float = 0.9
    b2: float = 0.99
    eps: float = 1e-8
    lr_schedule: str = "constant"
    # The pose network's learning rate as a multiple of ``lr`` (the paper: one rate, 1.0).
    pose_lr_factor: float = 1.0
    # The two networks, the loss and the data.
    depth: DepthNetConfig = DepthNetConfig()
    pose: PoseNetConfig = PoseNetConfig()
    loss: ObjectiveConfig = ObjectiveConfig()
    data: DataConfig = DataConfig()
    # How the run executes (not part of its identity).
    runtime: RuntimeConfig = RuntimeConfig()

    def __post_init__(self):
        for name in ("steps", "batch_size"):
            value = getattr(self, name)
            if not isinstance(value, int) or value < 1:
                raise ValueError(f"config {name}: must be a positive integer, got {value!r}")
        if self.height < MIN_SIZE or self.width < MIN_SIZE:
            raise ValueError(
                f"config height x width: the networks halve each side seven times and need at least "
                f"{MIN_SIZE} x {MIN_SIZE}, got {self.height} x {self.width}"
            )
        for name in ("lr", "pose_lr_factor", "eps"):
            if not (getattr(self, name) > 0 and math.isfinite(getattr(self, name))):
                raise ValueError(f"config {name}: must be positive and finite, got {getattr(self, name)}")
        if not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"config seed: must be an integer >= 0, got {self.seed!r}")
        if self.height > MAX_SIZE or self.width > MAX_SIZE:
            raise ValueError(f"config height x width: at most {MAX_SIZE} a side, got {self.height} x {self.width}")
        if not (0 <= self.b1 < 1 and 0 <= self.b2 < 1):
            raise ValueError(f"config b1, b2: must lie in [0, 1), got {self.b1}, {self.b2}")
        if self.lr_schedule not in ("constant", "cosine"):
            raise ValueError(f"config lr_schedule: expected 'constant' or 'cosine', got {self.lr_schedule!r}")
        if self.data.semantics != "none" and self.depth.semantic_encoder and self.depth.num_classes != NUM_CLASSES:
            # A label outside 0..num_classes-1 one-hot encodes as all zeros: the encoder
            # would silently see no class for it.
            raise ValueError(f"config depth.num_classes: the semantic maps hold Cityscapes trainIds 0..{NUM_CLASSES - 1}"
                             f" ({NUM_CLASSES} classes, 255 = ignore), got {self.depth.num_classes}")
        if self.data.semantics == "none":
            # Frozen, so the map-free consequences are set here, once, for every reader of
            # the config (the step, the checkpoint's copy, inference).
            terms = tuple(t for t in self.loss.terms if t not in ("ss", "road"))
            if not terms:
                raise ValueError(f"config data.semantics=none: loss.terms {self.loss.terms} has only semantic terms")
            object.__setattr__(self, "depth", dataclasses.replace(self.depth, semantic_encoder=False))
            object.__setattr__(self, "loss", dataclasses.replace(self.loss, terms=terms, semantic_mask=False))

    def map_free_changes(self) -> str:
        """What ``data.semantics="none"`` turned off (empty when maps are used)."""
        if self.data.semantics != "none":
            return ""
        return ("data.semantics=none: no semantic encoder, no mismatch mask M, no L_ss or L_road; training on "
                f"{', '.join(self.loss.terms)}")


def _parse(text: str, typ, key: str):
    origin = typing.get_origin(typ)
    try:
        if typ is bool:
            if text.lower() not in ("true", "false", "1", "0"):
                raise ValueError
            return text.lower() in ("true", "1")
        if typ in (int, float, str):
            return typ(text)
        if origin is tuple:
            args = typing.get_args(typ)
            inner = args[0]
            parts = [p for p in text.split(",") if p]
            return tuple(_parse(p, inner, key) for p in parts)
    except ValueError:
        raise ValueError(f"config override {key}={text}: expected a value of type {getattr(typ, '__name__', typ)}") from None
    raise ValueError(f"config override {key}: fields of type {typ} cannot be set by an override")


#: Fields that moved, old dotted key -> new: ``from_dict`` reads a checkpoint's config
#: written before the move, and an override of an old key names the new one.
MOVED = {
    **{f"pose_{name}": f"pose.{name}" for name in
       ("width", "translation_scale", "rotation_scale", "zero_init", "centred_inputs")},
    **{name: f"runtime.{name}" for name in ("checkpoint_every", "keep_checkpoints", "log_every", "image_every")},
    "depth.conv_impl": "runtime.conv_impl",
    "loss.ss_impl": "runtime.ss_impl",
    "data.workers": "runtime.workers",
    "data.prefetch": "runtime.prefetch",
}


def override(config, assignments: list[str]):
    """Applies ``key=value`` strings to a (nested) frozen dataclass config."""
    for item in assignments:
        key, sep, text = item.partition("=")
        if not sep:
            raise ValueError(f"config override {item!r}: expected key=value")
        key = key.strip()
        if key in MOVED:
            raise ValueError(f"config override {key}: this field is now {MOVED[key]} (--set {MOVED[key]}={text.strip()})")
        config = _set(config, key.split("."), text.strip(), key)
    return config


def _set(obj, path, text, full_key):
    fields = {f.name: f for f in dataclasses.fields(obj)}
    name = path[0]
    if name not in fields:
        raise ValueError(f"config override {full_key}: unknown key {name!r}; known: {', '.join(sorted(fields))}")
    current = getattr(obj, name)
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise ValueError(f"config override {full_key}: {name!r} has no sub-keys")
        return dataclasses.replace(obj, **{name: _set(current, path[1:], text, full_key)})
    if dataclasses.is_dataclass(current):
        raise ValueError(f"config override {full_key}: {name!r} is a group; set one of its keys, e.g. {name}.<key>")
    hints = typing.get_type_hints(type(obj))
    return dataclasses.replace(obj, **{name: _parse(text, hints[name], full_key)})


def available_configs() -> list[str]:
    """The config names shipped in ``sdjax/configs``."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.py") if not p.stem.startswith("_"))


def load_config(name_or_file: str, assignments: list[str] = ()) -> TrainConfig:
    """Loads ``sdjax/configs/<name>.py`` (or a path to such a file) and applies the
    ``key=value`` overrides in ``assignments``."""
    path = Path(name_or_file)
    if path.suffix != ".py":
        path = CONFIG_DIR / f"{name_or_file}.py"
    if not path.is_file():
        raise ValueError(f"config {name_or_file!r}: no such config file ({path}); available: {', '.join(available_configs())}")
    spec = importlib.util.spec_from_file_location(f"sdjax_config_{path.stem}", path)
    module = importlib.util.module_from_spec(spec)
    try:
        spec.loader.exec_module(module)
    except SyntaxError as e:
        raise ValueError(f"config {path}, line {e.lineno}: syntax error: {e.msg}") from None
    except Exception as e:  # noqa: BLE001 - a config file's own error, told at its line (not as a traceback)
        here = path.resolve()
        lines = [f.lineno for f in traceback.extract_tb(e.__traceback__) if Path(f.filename).resolve() == here]
        at = f", line {lines[-1]}" if lines else ""
        raise ValueError(f"config {path}{at}: {type(e).__name__}: {e}") from None
    config = getattr(module, "config", None)
    if not isinstance(config, TrainConfig):
        raise ValueError(f"config {path}: the file must define `config = TrainConfig(...)`")
    return override(config, list(assignments))


def to_dict(config) -> dict:
    """The config as nested plain dicts (JSON-ready)."""
    return dataclasses.asdict(config)


def identity(config: TrainConfig) -> dict:
    """What a run is, as ``to_dict`` does: everything but ``runtime`` (how it runs) and
    ``steps`` (how far it goes; part of the identity with the cosine schedule, whose
    learning rate at each step depends on it). Resuming a run needs these equal."""
    d = to_dict(config)
    del d["runtime"]
    if config.lr_schedule == "constant":
        del d["steps"]
    return d


def _migrate(d: dict) -> dict:
    """A ``to_dict`` tree of an older sdjax with its moved fields (``MOVED``) put where
    they are now."""
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in d.items()}
    for old, new in MOVED.items():
        *old_parent, old_name = old.split(".")
        parent = d[old_parent[0]] if old_parent else d
        if not isinstance(parent, dict) or old_name not in parent:
            continue
        value = parent.pop(old_name)
        group, name = new.split(".")
        d.setdefault(group, {}).setdefault(name, value)
    return d


def from_dict(d: dict) -> TrainConfig:
    """Inverse of ``to_dict`` (for the copy of the config a checkpoint holds); reads the
    configs of older checkpoints too (``MOVED``; fields added since take their defaults,
    fields removed are dropped)."""
    d = _migrate(d)

    def build(cls, values):
        hints = typing.get_type_hints(cls)
        kwargs = {}
        for f in dataclasses.fields(cls):
            if f.name not in values:  # a field added after the checkpoint was written
                continue
            v = values[f.name]
            t = hints[f.name]
            if dataclasses.is_dataclass(t):
                v = build(t, v)
            elif typing.get_origin(t) is tuple:
                v = tuple(v)
            kwargs[f.name] = v
        return cls(**kwargs)

    return build(TrainConfig, d)
