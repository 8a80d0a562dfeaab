"""Mission upload + verification time, on loopback and through a 20 % lossy relay.

Against the simulated PX4 (``sim.px4``) over real UDP, with the MAVSDK drone link
(``fleet.drone``): for each size, the time to upload a mission (until the vehicle's
MISSION_ACK), to verify it (download and compare), and separately the wait until the
vehicle reports it valid. The baseline, measured in the same run, is MAVSDK's own
``mission_raw`` transfer (``LinkOptions(transfer="mission_raw")``); on the lossy link
it is tried with a single attempt and reported as failed when it gives up.

Target: ≤ 0.5 s to upload and verify 400 items on loopback.

    python bench/mavlink.py                # table
    python bench/mavlink.py --json
    python bench/mavlink.py --sizes 100 400 --repeats 5 --lossy-repeats 2
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import socket
import statistics
import sys
import time
from dataclasses import dataclass

from coglance.errors import LinkError
from coglance.fleet.drone import LinkOptions, MavsdkDroneLink
from coglance.fleet.mavlink_mission import AerialMission, MissionItem, compare_items, renumbered
from coglance.sim.px4 import SimulatedPX4, VehicleConfig
from coglance.sim.relay import LinkImpairment, LossyRelay


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def mission(n: int, salt: int) -> AerialMission:
    items = [
        MissionItem(
            seq=0,
            frame=6,
            command=16,
            param1=1.0,
            param2=1.0,
            param4=float((i * 45) % 360),
            x=473977420 + 25 * (i % 40),
            y=85455940 + 25 * (i // 40),
            z=10.0 + salt * 0.1,
        )
        for i in range(n)
    ]
    return AerialMission(items=renumbered(items))


@dataclass
class Row:
    link: str
    transfer: str
    items: int
    runs: int
    failed: int
    upload_s: float | None
    verify_s: float | None
    total_s: float | None
    valid_s: float | None


async def measure(
    sizes: list[int], repeats: int, *, lossy: bool, transfer: str, seed0: int
) -> list[Row]:
    port = free_port()
    relay = None
    if lossy:
        relay = LossyRelay(("127.0.0.1", port), impairment=LinkImpairment(drop=0.2), seed=seed0)
        relay.start()
    target = relay.vehicle_port if relay else port
    vehicle = SimulatedPX4(
        VehicleConfig(mavlink=f"udpout:127.0.0.1:{target}", speedup=20.0, gps_fix_delay_s=1.0)
    ).start()
    opts = LinkOptions(
        transfer=transfer,
        upload_attempts=1 if transfer == "mission_raw" and lossy else 6,
        transfer_timeout_s=30.0,
    )
    link = MavsdkDroneLink("bench", options=opts)
    rows = []
    try:
        await link.connect(f"udpin://127.0.0.1:{port}", timeout_s=15.0)
        await link.wait_healthy(timeout_s=30.0)
        salt = 0
        for n in sizes:
            ups, vers, valids, failed = [], [], [], 0
            for r in range(repeats):
                salt += 1
                if relay is not None:
                    relay.reseed(seed0 + r)
                m = mission(n, salt)
                try:
                    report = await link.upload_mission(m)
                except LinkError as exc:
                    failed += 1
                    logging.getLogger("bench").warning("%s %d items: %s", transfer, n, exc)
                    await asyncio.sleep(1.0)
                    continue
                assert compare_items(m.items, await link.download_mission()) == []
                ups.append(report.upload_s)
                vers.append(report.verify_s)
                valids.append(report.valid_s)
            med = statistics.median
            ok = bool(ups)
            rows.append(
                Row(
                    link="lossy 20%" if lossy else "loopback",
                    transfer=transfer,
                    items=n,
                    runs=repeats,
                    failed=failed,
                    upload_s=med(ups) if ok else None,
                    verify_s=med(vers) if ok else None,
                    total_s=med([a + b for a, b in zip(ups, vers, strict=True)]) if ok else None,
                    valid_s=med(valids) if ok else None,
                )
            )
    finally:
        await link.close()
        vehicle.stop()
        if relay is not None:
            relay.stop()
    return rows


def fmt(v: float | None) -> str:
    return "failed" if v is None else f"{v:7.3f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--sizes", type=int, nargs="+", default=[100, 400, 1000])
    ap.add_argument("--repeats", type=int, default=5, help="runs per size on loopback")
    ap.add_argument("--lossy-repeats", type=int, default=3, help="seeded runs per size, lossy")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr)
    t0 = time.monotonic()
    rows: list[Row] = []
    for lossy, repeats in ((False, args.repeats), (True, args.lossy_repeats)):
        for transfer in ("robust", "mission_raw"):
            sizes = args.sizes if not (lossy and transfer == "mission_raw") else args.sizes[:1]
            rows += asyncio.run(
                measure(sizes, repeats, lossy=lossy, transfer=transfer, seed0=args.seed)
            )
    if args.json:
        print(json.dumps([vars(r) for r in rows], indent=2))
        return 0
    print("mission upload + verify (download and compare), median seconds")
    head = ("link", "transfer", "items", "runs", "failed", "upload", "verify", "total", "valid")
    print("{:10} {:12} {:>5} {:>4} {:>6} {:>7} {:>7} {:>7} {:>7}".format(*head), "vs mission_raw")
    base = {(r.link, r.items): r for r in rows if r.transfer == "mission_raw"}
    for r in rows:
        b = base.get((r.link, r.items))
        ratio = ""
        if r.transfer == "robust" and b is not None:
            if b.total_s is None:
                ratio = "baseline failed"
            elif r.total_s is not None:
                ratio = f"{r.total_s / b.total_s:.2f}x"
        times = " ".join(fmt(t) for t in (r.upload_s, r.verify_s, r.total_s, r.valid_s))
        print(f"{r.link:10} {r.transfer:12} {r.items:5d} {r.runs:4d} {r.failed:6d} {times} {ratio}")
    loop400 = [r for r in rows if (r.link, r.transfer, r.items) == ("loopback", "robust", 400)]
    if loop400 and loop400[0].total_s is not None:
        t = loop400[0].total_s
        verdict = "met" if t <= 0.5 else "MISSED"
        print(f"target: 400 items on loopback in <= 0.5 s: {t:.3f} s ({verdict})")
    print(f"(bench ran {time.monotonic() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
