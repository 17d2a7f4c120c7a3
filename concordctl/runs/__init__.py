"""Runs: a learner trained on a stream, teammate by teammate, into a run folder (config.json,
state.json, curves.jsonl, checkpoints), resumable; and the run folder's checks and locks.  Above the
learners and the streams, below evaluation, report and sweeps."""
