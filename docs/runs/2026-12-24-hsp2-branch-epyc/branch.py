"""Train one teammate of a finished run again from the checkpoint before it, with some settings changed.
python branch.py SRC_RUN TASK OUT key=value ...   (TASK 1-based; trains that teammate only, then stops)"""
import json, shutil, sys
from pathlib import Path
from concordctl.runs.run import train

src, task, out = Path(sys.argv[1]), int(sys.argv[2]), Path(sys.argv[3])
over = dict(a.split("=", 1) for a in sys.argv[4:])
config = json.loads((src / "config.json").read_text())
for k, v in over.items():
    old = config["learner"][k]
    config["learner"][k] = type(old)(v) if not isinstance(old, bool) else v == "true"
out.mkdir(parents=True)
(out / "config.json").write_text(json.dumps(config, indent=1))
ck = f"task-{task - 1:02d}"
shutil.copytree(src / "checkpoints" / ck, out / "checkpoints" / ck)
(out / "state.json").write_text(json.dumps({"finished_tasks": task - 1, "total_tasks": 12, "complete": False,
                                            "total_steps": (task - 1) * 1_000_000}))
keep = [l for l in (src / "curves.jsonl").read_text().splitlines() if json.loads(l)["stage"] < task]
(out / "curves.jsonl").write_text("\n".join(keep) + "\n")
print(json.dumps(over), "->", out)
train(out, config, stop_after=task)
