"""How late the server's ticks come with N games at once: ``python -m concordctl.play.bench``.

Starts ``concordctl play serve`` in a subprocess (a zoo of one scripted all-rounder, built here),
plays N games at once from websocket clients in this process that press a random key every tick,
and prints, per N, the worst and the mean delay of a tick after its due time (from each recording's
``tick_late_s``), the steps per second each game got (from its per-step times: a server that falls
behind more than a tick goes on from the late tick, so its games slow down rather than rush), and
the size of a recorded game file.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import numpy as np


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


async def _game(port: int, seat: dict, seed: int) -> dict:
    import websockets

    rng = np.random.default_rng(seed)
    names = ["north", "south", "east", "west", "stay", "interact"]
    async with websockets.connect(f"ws://127.0.0.1:{port}/ws/{seat['game']}", max_size=None) as ws:
        await ws.send(json.dumps({"token": seat["token"]}))
        async for raw in ws:
            msg = json.loads(raw)
            if msg["type"] == "end":
                return msg
            await ws.send(json.dumps({"action": names[int(rng.integers(6))]}))
    raise RuntimeError("socket closed early")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--games", type=int, nargs="+", default=[1, 8, 32])
    ap.add_argument("--tick-rate", type=float, default=6.0)
    ap.add_argument("--horizon", type=int, default=120)
    ap.add_argument("--layout", default="cramped_room")
    args = ap.parse_args(argv)
    from concordctl.zoo.game_records import read_sets
    from concordctl.teammates.scripted import scripted_records
    from concordctl.teammates.store import ZooWriter

    root = Path(tempfile.mkdtemp(prefix="concordctl-play-bench-"))
    with ZooWriter(root / "zoo.h5") as w:
        for rec in scripted_records(args.layout, roles=("all",), episodes=1):
            w.put(rec)
    port = _free_port()
    proc = subprocess.Popen([sys.executable, "-m", "concordctl.cli.main", "play", "serve", "--layout", args.layout,
                             "--zoo", str(root / "zoo.h5"), "--port", str(port), "--tick-rate", str(args.tick_rate),
                             "--horizon", str(args.horizon), "--out", str(root / "games"), "--study", "bench"],
                            stdout=open(root / "server.log", "w"), stderr=subprocess.STDOUT)
    url = f"http://127.0.0.1:{port}"
    try:
        for _ in range(1800):  # up to 3 min: a loaded machine starts python slowly
            try:
                urllib.request.urlopen(url + "/api/config", timeout=1)
                break
            except OSError:
                time.sleep(0.1)
        partner = f"zoo:{args.layout}/script-all"
        for n in args.games:
            seats = []
            for _ in range(n):
                req = urllib.request.Request(url + "/api/join", data=json.dumps({"partner": partner}).encode(),
                                             headers={"Content-Type": "application/json"})
                seats.append(json.loads(urllib.request.urlopen(req).read()))

            async def run_all():
                return await asyncio.gather(*(_game(port, s, i) for i, s in enumerate(seats)))

            t0 = time.perf_counter()
            ends = asyncio.run(run_all())
            wall = time.perf_counter() - t0
            files = [root / "games" / "bench" / f"{s['game']}.h5" for s in seats]
            for _ in range(100):
                if all(f.exists() for f in files):
                    break
                time.sleep(0.1)
            sets = read_sets(files)
            late = np.array([s.provenance["tick_late_s"]["max"] for s in sets])
            mean = np.array([s.provenance["tick_late_s"]["mean"] for s in sets])
            size = np.mean([f.stat().st_size for f in files])
            rates = [(len(x.arrays["time"]) - 1) / max(float(x.arrays["time"][-1] - x.arrays["time"][0]), 1e-9)
                     for x in sets]
            print(f"{n:3d} games at {args.tick_rate:g} steps/s, {args.horizon} steps: all complete "
                  f"{all(e['complete'] for e in ends)}; tick delay worst {late.max() * 1000:.1f} ms, mean "
                  f"{mean.mean() * 1000:.2f} ms; steps/s per game {min(rates):.2f}-{max(rates):.2f}; {wall:.1f} s wall; "
                  f"a recorded game {size / 1024:.1f} KiB",
                  flush=True)
    finally:
        proc.terminate()
        proc.wait(10)


if __name__ == "__main__":
    main()
