"""The things a user runs, each a function the command line calls with parsed arguments.

``run_training`` and ``launch_local`` (``sdjax train``), ``eval_depth`` / ``eval_pose`` (``sdjax eval``),
``main_job`` (``sdjax demo``: train, evaluate, report), ``predict_files``
(``sdjax predict``) and ``run_geometry_demo`` (``sdjax geometry-demo``).
"""

from sdjax.jobs.evaluate import eval_depth, eval_pose, load_gt_depths, save_json, synthetic_drives
from sdjax.jobs.geometry_demo import run_geometry_demo
from sdjax.jobs.predict import predict_files
from sdjax.jobs.report import main_job
from sdjax.jobs.train import ProcessFailed, launch_local, run_training

__all__ = ["ProcessFailed", "eval_depth", "eval_pose", "load_gt_depths", "main_job", "predict_files", "run_geometry_demo",
           "launch_local", "run_training", "save_json", "synthetic_drives"]
