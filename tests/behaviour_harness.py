"""Behaviour-equality harness for refactoring the learners (issue #22).

Trains every learner through ``concordctl train``'s own path (the command line, in a subprocess)
on the quick start's stream with a tiny budget and one torch thread, evaluates each run with
``concordctl eval matrix``, and writes one JSON digest: per learner, the matrix ``P``, every test
episode's return, the training curves (every field but wall-clock ones) and a SHA-256 of every
checkpoint file (weights, recogniser buffer, meta without timings).  Two digests written on the
same machine before and after a refactoring must be equal to the last digit.

    python tests/behaviour_harness.py record /tmp/base.json            # at the base commit
    python tests/behaviour_harness.py record /tmp/new.json             # after a change
    python tests/behaviour_harness.py compare /tmp/base.json /tmp/new.json

``--algos vanilla,ewc`` restricts the learners; ``--steps`` sets the budget per teammate (20k).
Not a pytest test: it takes minutes (the recogniser dominates Concord's share).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
ALGOS = ["vanilla", "ewc", "clear", "oracle", "concord", "concord-id"]
# wall-clock fields: they differ between two runs of the same numbers
_TIMING_KEYS = {"seconds", "steps_per_s", "elapsed", "wall", "time", "timings", "sps", "fps", "eta"}


def _cli(*args: str) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    r = subprocess.run([sys.executable, "-m", "concordctl.cli.main", *args], cwd=ROOT, env=env,
                       capture_output=True, text=True)
    if r.returncode:
        raise SystemExit(f"concordctl {' '.join(args)} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}")


def _strip(x):
    """``x`` without wall-clock fields (anywhere in nested dicts)."""
    if isinstance(x, dict):
        return {k: _strip(v) for k, v in x.items() if k not in _TIMING_KEYS and not k.endswith("_seconds")}
    if isinstance(x, list):
        return [_strip(v) for v in x]
    return x


def _digest_run(run: Path) -> dict:
    matrix = json.loads((run / "eval" / "matrix.json").read_text())
    curves = [_strip(json.loads(line)) for line in (run / "curves.jsonl").read_text().splitlines() if line.strip()]
    files = {}
    for f in sorted((run / "checkpoints").rglob("*")):
        if f.is_file():
            rel = str(f.relative_to(run))
            if f.suffix == ".json":
                files[rel] = _strip(json.loads(f.read_text()))
            else:
                files[rel] = hashlib.sha256(f.read_bytes()).hexdigest()
    out = {"P": matrix["P"], "episodes": matrix["episodes"], "metrics": matrix["metrics"], "curves": curves,
           "checkpoint_files": files}
    emb = run / "eval" / "embeddings.json"
    if emb.exists():
        out["embeddings"] = json.loads(emb.read_text())
    return out


def record(path: Path, algos: list[str], steps: str) -> None:
    digest = {"steps_per_teammate": steps, "runs": {}}
    with tempfile.TemporaryDirectory() as tmp:
        zoo = Path(tmp) / "cramped_room.h5"
        _cli("zoo", "build", "--layout", "cramped_room", "--scripted", "--out", str(zoo))
        for algo in algos:
            run = Path(tmp) / algo
            _cli("train", "--stream", "stream_specs/quickstart.yaml", "--algo", algo, "--seed", "0",
                 "--steps-per-teammate", steps, "--zoo", str(zoo), "--out", str(run), "--threads", "1", "--quiet")
            cfg = json.loads((run / "config.json").read_text())
            cfg["stream"]["zoo"] = str(zoo)
            (run / "config.json").write_text(json.dumps(cfg))
            _cli("eval", "matrix", "--run", str(run))
            digest["runs"][algo] = _digest_run(run)
            print(f"{algo}: P = {digest['runs'][algo]['P']}", flush=True)
    path.write_text(json.dumps(digest, indent=1, sort_keys=True))


def _diff(a, b, where: str, out: list[str]) -> None:
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(a.keys() | b.keys()):
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in {'new' if k not in a else 'base'}")
            else:
                _diff(a[k], b[k], f"{where}.{k}", out)
    elif isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for i, (x, y) in enumerate(zip(a, b)):
            _diff(x, y, f"{where}[{i}]", out)
    elif a != b:
        out.append(f"{where}: {str(a)[:80]} != {str(b)[:80]}")


def compare(base: Path, new: Path) -> int:
    a, b = json.loads(base.read_text()), json.loads(new.read_text())
    out: list[str] = []
    for algo in a["runs"]:
        if algo not in b["runs"]:
            out.append(f"{algo}: missing from {new}")
            continue
        _diff(a["runs"][algo], b["runs"][algo], algo, out)
    for line in out[:40]:
        print(line)
    print(f"{len(out)} difference(s) over {', '.join(a['runs'])}")
    return 1 if out else 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("record")
    r.add_argument("out", type=Path)
    r.add_argument("--algos", default=",".join(ALGOS))
    r.add_argument("--steps", default="20k")
    c = sub.add_parser("compare")
    c.add_argument("base", type=Path)
    c.add_argument("new", type=Path)
    args = ap.parse_args()
    if args.cmd == "record":
        record(args.out, args.algos.split(","), args.steps)
        return 0
    return compare(args.base, args.new)


if __name__ == "__main__":
    sys.exit(main())
