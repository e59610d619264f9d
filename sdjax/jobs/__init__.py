"""The things a user runs, each a function the command line calls with parsed arguments.

``run_training`` (``sdjax train``; a local multi-process launch is ``sdjax.train.distributed.launch_local``), ``eval_depth`` / ``eval_pose`` (``sdjax eval``),
``run_demo`` (``sdjax demo``: train, evaluate, report), ``predict_files``
(``sdjax predict``), ``export_model`` (``sdjax export``) and ``run_geometry_demo``
(``sdjax geometry-demo``).
"""

from sdjax.jobs.evaluate import eval_depth, eval_pose, load_gt_depths, save_json, synthetic_drives
from sdjax.jobs.export import export_model
from sdjax.jobs.geometry_demo import run_geometry_demo
from sdjax.jobs.predict import predict_files
from sdjax.jobs.demo import run_demo
from sdjax.jobs.train import run_training

__all__ = ["eval_depth", "eval_pose", "export_model", "load_gt_depths", "run_demo", "predict_files", "run_geometry_demo",
           "run_training", "save_json", "synthetic_drives"]
