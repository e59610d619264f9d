"""Every benchmark of the performance page, one after the other, each in its own process.

    python experiments/bench_docs.py --out docs/results/performance

Writes one ``--json`` file per benchmark into ``--out`` (``step_<conv_impl>.json``,
``loss_<ss_impl>.json``, ``layers.json``, ``scaling.json``, ``render.json``,
``pipeline.json``); a file already there is kept, so an interrupted run resumes
(``--force`` runs everything again, ``--only NAME ...`` a part). ``docs/performance.md``'s
tables are these files rendered by each benchmark's ``markdown`` (checked by
``tests/test_tables.py``). The benchmarks run one at a time: on a shared machine, two at
once would measure each other.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def benchmarks(out: Path, pipeline_data: Path) -> dict[str, list[str]]:
    """Output file name -> the command that writes it."""
    py = [sys.executable]
    runs = {f"step_{impl}.json": [*py, str(HERE / "bench.py"), "--steps", "3", "--set", f"runtime.conv_impl={impl}",
                                  "--json", str(out / f"step_{impl}.json")] for impl in ("fast", "xla", "onednn")}
    runs |= {f"loss_{impl}.json": [*py, str(HERE / "bench_loss.py"), "--ss-impl", impl, "--json",
                                   str(out / f"loss_{impl}.json")] for impl in ("xla", "native")}
    runs["layers.json"] = [*py, str(HERE / "bench_layers.py"), "--impl", "fast", "onednn", "--json",
                           str(out / "layers.json")]
    runs["scaling.json"] = [*py, str(HERE / "bench_scaling.py"), "--json", str(out / "scaling.json")]
    runs["render.json"] = [*py, str(HERE / "bench_render.py"), "--json", str(out / "render.json")]
    runs["pipeline.json"] = [*py, str(HERE / "bench_pipeline.py"), "--data", str(pipeline_data), "--json",
                             str(out / "pipeline.json")]
    return runs


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], epilog=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--out", type=Path, default=Path("runs/bench_docs"), help="where the JSON files go "
                   "(default: runs/bench_docs; the docs' are in docs/results/performance)")
    p.add_argument("--pipeline-data", type=Path, default=Path("runs/bench_pipeline_data"),
                   help="the input-pipeline benchmark's synthetic KITTI export (made once, reused)")
    p.add_argument("--only", nargs="+", metavar="NAME", help="run these files' benchmarks only (e.g. step_fast.json)")
    p.add_argument("--force", action="store_true", help="run a benchmark whose file exists again")
    args = p.parse_args(argv)
    runs = benchmarks(args.out, args.pipeline_data)
    if args.only and (unknown := sorted(set(args.only) - set(runs))):
        p.error(f"--only: unknown {unknown}; expected some of {sorted(runs)}")
    args.out.mkdir(parents=True, exist_ok=True)
    t_all = time.perf_counter()
    for name, cmd in runs.items():
        if args.only and name not in args.only:
            continue
        if (args.out / name).exists() and not args.force:
            print(f"bench_docs: {name} exists, kept (--force to run it again)", flush=True)
            continue
        print(f"bench_docs: {name}: {' '.join(cmd[1:])}", flush=True)
        t0 = time.perf_counter()
        if subprocess.run(cmd).returncode:
            print(f"bench_docs: {name} failed; the files before it are kept", file=sys.stderr)
            return 1
        print(f"bench_docs: {name} in {time.perf_counter() - t0:.0f} s", flush=True)
    print(f"bench_docs: {time.perf_counter() - t_all:.0f} s in all")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
