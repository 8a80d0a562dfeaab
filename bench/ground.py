"""Benchmark of the ground link: route push latency over HTTP on loopback.

For routes of 10 and 1000 waypoints, times ``GroundLink.push_route`` end to end (JSON
encoding, HTTP on a loopback socket, validation and the revision check in the agent,
handing the route to the simulated quadruped, the answer parsed) — every push a new
revision, so the agent really applies each one — and an idempotent re-send of an
installed revision. The baseline, measured in the same run, is the smallest request
the API has (``GET /v1/status``); the table gives p50/p99 and the ratio of each p50
to the baseline's.

The agent runs in its own process (``coglance ground-agent``, as on the robot) by
default; ``--agent thread`` serves it from a thread of this process instead (how the
mission controller runs the simulated robot; the two share one interpreter).

Run: ``python bench/ground.py [--pushes 200] [--agent process|thread]``.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import selectors
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Awaitable, Callable
from pathlib import Path

import numpy as np

from coglance.fleet.geo import LocalFrame
from coglance.fleet.ground import GroundRoute, GroundWaypoint, WaypointKind
from coglance.fleet.ground_link import GroundLink

_REPO = Path(__file__).resolve().parents[1]

FRAME = LocalFrame(origin_lat_deg=47.397742, origin_lon_deg=8.545594, origin_alt_m=488.0)


def synthetic_route(n: int, revision: int) -> GroundRoute:
    """``n`` waypoints on a lawnmower pattern; every 5th is a viewpoint."""
    i = np.arange(n)
    e = (i % 20) * 2.0
    n_m = (i // 20) * 2.0
    lat, lon, _ = FRAME.to_wgs84(e, n_m, np.zeros(n))
    wps = []
    for k in range(n):
        if k % 5 == 4:
            wps.append(
                GroundWaypoint(
                    lat_deg=float(lat[k]),
                    lon_deg=float(lon[k]),
                    kind=WaypointKind.VIEWPOINT,
                    heading_deg=float(k * 7 % 360),
                    hold_s=2.0,
                    task_id=f"occ-{k}",
                )
            )
        else:
            wps.append(
                GroundWaypoint(lat_deg=float(lat[k]), lon_deg=float(lon[k]), kind=WaypointKind.VIA)
            )
    return GroundRoute(route_id="bench", revision=revision, robot_id="spot", waypoints=tuple(wps))


async def timed(fn: Callable[[], Awaitable[object]], count: int) -> np.ndarray:
    out = np.empty(count)
    for k in range(count):
        t0 = time.perf_counter()
        await fn()
        out[k] = time.perf_counter() - t0
    return out * 1e3


async def measure(url: str, token: str, pushes: int) -> list[tuple[str, np.ndarray]]:
    rows: list[tuple[str, np.ndarray]] = []
    async with GroundLink(url, token=token, frame=FRAME, retries=0, timeout_s=30.0) as link:
        for _ in range(20):  # warm up the connection and both sides' code paths
            await link.status()
        rows.append(("GET /v1/status (baseline)", await timed(link.status, pushes)))
        revision = 0
        for n in (10, 1000):
            routes = [synthetic_route(n, revision + k + 1) for k in range(pushes)]
            revision += pushes
            fresh = iter(routes)

            def push_next(fresh=fresh):  # type: ignore[no-untyped-def]
                return link.push_route(next(fresh))

            def resend(last=routes[-1]):  # type: ignore[no-untyped-def]
                return link.push_route(last)

            rows.append((f"push {n:>4} waypoints, new revision", await timed(push_next, pushes)))
            rows.append((f"push {n:>4} waypoints, re-send", await timed(resend, pushes)))
    return rows


def start_process_agent(tmp: Path) -> tuple[subprocess.Popen, str, str]:
    token = "bench-token"
    token_file = tmp / "token"
    token_file.write_text(token)
    token_file.chmod(0o600)
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "coglance.mission.cli", "ground-agent", "--listen", "127.0.0.1:0",
            "--token-file", str(token_file), "--start", "47.397742,8.545594",
        ],
        stdout=subprocess.PIPE, text=True, cwd=_REPO,
        env=dict(os.environ),
    )  # fmt: skip
    sel = selectors.DefaultSelector()
    assert proc.stdout is not None
    sel.register(proc.stdout, selectors.EVENT_READ)
    if not sel.select(timeout=60):
        proc.kill()
        raise SystemExit("the ground agent did not start")
    line = proc.stdout.readline()
    return proc, line.split()[4].removesuffix("/v1"), token


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pushes", type=int, default=200, help="requests per row (default 200)")
    ap.add_argument("--agent", choices=["process", "thread"], default="process")
    args = ap.parse_args()

    if args.agent == "process":
        with tempfile.TemporaryDirectory() as tmp:
            proc, url, token = start_process_agent(Path(tmp))
            try:
                rows = asyncio.run(measure(url, token, args.pushes))
            finally:
                proc.send_signal(signal.SIGTERM)
                proc.wait(timeout=15)
    else:
        from coglance.sim.quadruped import start_sim_agent

        agent = start_sim_agent(frame=FRAME)
        try:
            rows = asyncio.run(measure(agent.base_url, agent.token, args.pushes))
        finally:
            agent.stop()

    base = float(np.percentile(rows[0][1], 50))
    print(f"ground link on loopback, agent in a {args.agent}, {args.pushes} requests per row")
    print(f"{'request':<36} {'p50 ms':>8} {'p99 ms':>8} {'p50 / baseline':>15}")
    for name, ms in rows:
        p50, p99 = np.percentile(ms, [50, 99])
        print(f"{name:<36} {p50:8.2f} {p99:8.2f} {p50 / base:15.1f}")


if __name__ == "__main__":
    main()
