"""Train a learner on a stream's first teammate only (the run's own code path), with --set style overrides.
python first.py STREAM ALGO SEED OUT [key=value ...]"""
import sys
from pathlib import Path
from concordctl.streams import load_stream
from concordctl.runs.run import prepare_run, train

stream, algo, seed, out = sys.argv[1], sys.argv[2], int(sys.argv[3]), Path(sys.argv[4])
over = dict(a.split("=", 1) for a in sys.argv[5:])
over["threads"] = "1"
spec = load_stream(stream)
run_dir, config = prepare_run(spec, algo, seed, over, out, resume=False, force=False)
train(run_dir, config, stop_after=1)
