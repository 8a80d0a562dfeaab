"""Start and stop a real PX4 SITL (SIH quadrotor) through its ``px4-sih`` script.

The real autopilot is what the drone side must work against; the simulated vehicle
(:mod:`sim.px4`) is a stand-in that is diffed against it (:mod:`sim.fidelity`). The
script's location comes from the environment variable :data:`ENV_VAR`
(``COGLANCE_PX4_SIH``); :func:`script_from_env` returns ``None`` when it is unset, and
tests that need PX4 skip with that reason.

``px4-sih start`` prints ``url=…``, ``pid=…``, ``workdir=…``; every start is a clean
vehicle. Instance *N* binds UDP 14580+N (and 18570+N, 14280+N, 13030+N, 19410+N) and
sends to 127.0.0.1:14540+N as system N+1; :func:`free_instance` picks an *N* whose
ports are free.

A PX4 build whose ``bin/px4-<module>`` command aliases were copied as plain files (a
symbolic link flattened into a three-byte text file saying ``px4``, with no execute
bit) cannot run its start-up script: every ``px4-param`` call fails with "Permission
denied" and no airframe is loaded. :func:`runnable_script` detects that and runs the
script from a private shadow directory whose aliases are links to the real binary;
the build itself is never written to.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import shutil
import socket
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from coglance.errors import SimulationError

__all__ = [
    "ENV_VAR",
    "Px4Sitl",
    "SitlInstance",
    "free_instance",
    "runnable_script",
    "script_from_env",
]

ENV_VAR = "COGLANCE_PX4_SIH"
#: UDP ports PX4 SITL instance N binds, as offsets from N.
_PORT_BASES = (14540, 14580, 18570, 14280, 13030, 19410)


def script_from_env() -> Path | None:
    """The ``px4-sih`` script named by ``$COGLANCE_PX4_SIH``, or ``None`` when unset.

    Raises
    ------
    SimulationError
        The variable is set but names no executable file.
    """
    value = os.environ.get(ENV_VAR, "").strip()
    if not value:
        return None
    path = Path(value)
    if not path.is_file() or not os.access(path, os.X_OK):
        raise SimulationError(
            f"${ENV_VAR}={value!r} is not an executable file; point it at PX4's px4-sih "
            "script (e.g. ../shared/px4-sitl/px4-sih) or unset it"
        )
    return path


def _flattened(alias: Path) -> bool:
    """A ``px4-<module>`` alias that is a plain file naming ``px4`` instead of a link."""
    if alias.is_symlink() or not alias.is_file():
        return False
    if os.access(alias, os.X_OK) and alias.stat().st_size > 16:
        return False
    with contextlib.suppress(OSError):
        return alias.read_bytes().strip() == b"px4"
    return False


def runnable_script(script: Path, shadow_root: Path) -> Path:
    """``script``, or a copy in ``shadow_root`` whose command aliases work (see the module
    docstring). The copy's ``bin/`` links every alias to the build's ``px4`` binary and
    everything else to the build's own files; ``etc`` links to the build's."""
    home = script.resolve().parent
    bin_dir = home / "bin"
    aliases = sorted(bin_dir.glob("px4-*")) if bin_dir.is_dir() else []
    if not any(_flattened(a) for a in aliases):
        return script
    shadow = shadow_root / "px4-sitl"
    if not (shadow / "px4-sih").exists():
        (shadow / "bin").mkdir(parents=True, exist_ok=True)
        for f in bin_dir.iterdir():
            target = bin_dir / "px4" if _flattened(f) else f
            link = shadow / "bin" / f.name
            if not link.exists():
                link.symlink_to(target)
        if not (shadow / "etc").exists():
            (shadow / "etc").symlink_to(home / "etc")
        shutil.copy2(script, shadow / "px4-sih")
    return shadow / "px4-sih"


def _udp_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance(start: int = 0, *, limit: int = 20) -> int:
    """The lowest instance number ≥ ``start`` whose UDP ports are all free."""
    for n in range(start, start + limit):
        if all(_udp_free(base + n) for base in _PORT_BASES):
            return n
    raise SimulationError(
        f"no free PX4 SITL instance in {start}…{start + limit - 1}: their UDP ports "
        "(14540+N, 14580+N, 18570+N, …) are taken"
    )


@dataclass(frozen=True, kw_only=True)
class SitlInstance:
    """A started PX4: the URL a MAVSDK client opens, its process and work directory."""

    url: str
    pid: int
    workdir: Path
    instance: int
    speed: float
    system_id: int

    @property
    def log_path(self) -> Path:
        return self.workdir / "px4.log"


class Px4Sitl:
    """One PX4 SITL process, as a context manager::

        with Px4Sitl(script, home=(47.397742, 8.545594, 488.0), speed=5) as px4:
            ...  # MAVSDK: px4.url

    Parameters
    ----------
    script
        PX4's ``px4-sih`` script.
    home
        Boot position (latitude, longitude in degrees, altitude AMSL in metres).
    speed
        ``PX4_SIM_SPEED_FACTOR`` (lockstep, this many times real time).
    instance
        Instance number; ``None`` picks a free one.
    """

    def __init__(
        self,
        script: Path,
        *,
        home: tuple[float, float, float] = (47.397742, 8.545594, 488.0),
        speed: float = 1.0,
        instance: int | None = None,
    ) -> None:
        if not speed > 0:
            raise SimulationError(f"PX4 speed factor must be > 0, got {speed}")
        self.script = script
        self.home = home
        self.speed = speed
        self.instance = instance
        self._tmp: tempfile.TemporaryDirectory[str] | None = None
        self.started: SitlInstance | None = None

    def start(self) -> SitlInstance:
        if self.started is not None:
            return self.started
        self._tmp = tempfile.TemporaryDirectory(prefix="coglance-px4-")
        root = Path(self._tmp.name)
        script = runnable_script(self.script, root)
        n = free_instance() if self.instance is None else self.instance
        lat, lon, alt = self.home
        cmd = [
            str(script), "start", "--instance", str(n), "--home", f"{lat:.7f},{lon:.7f},{alt:.2f}",
            "--workdir", str(root / "work"),
        ]  # fmt: skip
        if self.speed != 1.0:
            cmd += ["--speed", f"{self.speed:g}"]
        try:
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=60, check=False)
        except (OSError, subprocess.TimeoutExpired) as exc:
            self._cleanup()
            raise SimulationError(f"cannot start PX4 SITL with {script}: {exc}") from exc
        fields = dict(line.split("=", 1) for line in out.stdout.splitlines() if "=" in line)
        if out.returncode != 0 or not {"url", "pid", "workdir"} <= set(fields):
            self._cleanup()
            raise SimulationError(
                f"PX4 SITL did not start ({script} exited {out.returncode}): "
                f"{(out.stderr or out.stdout).strip()[-400:]}"
            )
        self.started = SitlInstance(
            url=fields["url"].strip(),
            pid=int(fields["pid"]),
            workdir=Path(fields["workdir"].strip()),
            instance=n,
            speed=self.speed,
            system_id=n + 1,
        )
        # PX4 runs in its own session: stop it if this process exits without stop()
        atexit.register(self.stop)
        return self.started

    def stop(self) -> None:
        """Stop the process this object started (by its work directory) and clean up."""
        atexit.unregister(self.stop)
        if self.started is not None:
            script = runnable_script(self.script, Path(self._tmp.name)) if self._tmp else None
            if script is not None:
                with contextlib.suppress(OSError, subprocess.TimeoutExpired):
                    subprocess.run(
                        [str(script), "stop", "--workdir", str(self.started.workdir)],
                        capture_output=True,
                        timeout=15,
                        check=False,
                    )
            self.started = None
        self._cleanup()

    def _cleanup(self) -> None:
        if self._tmp is not None:
            with contextlib.suppress(OSError):
                self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> SitlInstance:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
