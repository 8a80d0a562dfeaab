"""The planner's side of the ground robot's WiFi link: an HTTP client of the agent.

:class:`GroundLink` is an async client (httpx) of the agent API in
:mod:`fleet.ground_agent`: push a :class:`~fleet.ground.GroundRoute`, read the status
(once or as a stream polled at a rate), hold, resume, fetch the latest camera frame
with its pose.

Reliability rules:

* Connection errors, timeouts and retryable 5xx answers are retried with exponential
  backoff (``backoff_s · 2^attempt``, capped at ``backoff_max_s``) up to ``retries``
  times; then :class:`~coglance.errors.LinkTimeout` (timeouts) or
  :class:`~coglance.errors.LinkError` is raised naming the request. Re-sending a route
  is safe: the agent is idempotent on ``(route_id, revision)``.
* A refusal (4xx) is never retried: routes raise
  :class:`~coglance.errors.UploadRejected` naming the field (and the waypoint index in
  ``item_index``), a bad token raises :class:`~coglance.errors.LinkError`.
* Restart recovery: every status read compares the agent's route with the one this link
  last installed. If the agent has no route or an older revision of it (it restarted),
  the link re-sends its revision with ``start_index`` = the first waypoint not yet
  reached in the last status it saw, so the robot carries on from there.
"""

from __future__ import annotations

import asyncio
import base64
import logging
import re
from collections.abc import AsyncIterator, Awaitable, Callable
from dataclasses import dataclass
from typing import Any

import httpx
import numpy as np
from pydantic import ValidationError

from coglance.errors import LinkError, LinkTimeout, UploadRejected
from coglance.fleet.geo import LocalFrame
from coglance.fleet.ground import GroundRoute
from coglance.fleet.ground_api import (
    API_PREFIX,
    ErrorBody,
    FrameBody,
    IntrinsicsBody,
    RobotState,
    RouteAccepted,
    RouteResult,
    StatusBody,
)

__all__ = [
    "CameraUnavailable",
    "GroundFrame",
    "GroundLink",
    "GroundStatus",
    "PushResult",
]

log = logging.getLogger("coglance.ground_link")

_WAYPOINT_FIELD = re.compile(r"^waypoints\[(\d+)\]")
#: The FrameBody fields a GroundFrame takes over as they are.
_FRAME_POSE = (
    "lat_deg",
    "lon_deg",
    "heading_deg",
    "camera_height_m",
    "camera_pitch_deg",
    "time_s",
    "intrinsics",
)


class CameraUnavailable(LinkError):
    """The agent has no camera to take a frame with."""


@dataclass(frozen=True, kw_only=True)
class GroundStatus:
    """The robot's status as the agent reported it (see ``GET /v1/status``).

    ``e_m``/``n_m`` are the position in the link's local frame (``None`` without a
    frame or a position fix). ``waypoint_index`` is the first waypoint not yet reached.
    """

    state: RobotState
    lat_deg: float | None
    lon_deg: float | None
    e_m: float | None
    n_m: float | None
    heading_deg: float | None
    speed_m_s: float
    route_id: str | None
    revision: int | None
    waypoint_index: int | None
    waypoint_count: int | None
    battery_pct: float | None
    last_error: str | None
    boot_id: str
    backend: str
    robot_id: str | None
    time_s: float

    @property
    def completed(self) -> bool:
        return self.state is RobotState.COMPLETED


@dataclass(frozen=True, kw_only=True)
class GroundFrame:
    """A camera frame from the ground robot and the pose it was taken from.

    ``image`` is RGB ``uint8`` of shape ``(height, width, 3)``; ``e_m``/``n_m`` the
    position in the link's local frame (``None`` without one); ``heading_deg`` clockwise
    from north; ``time_s`` the agent's clock at capture.
    """

    image: np.ndarray
    lat_deg: float
    lon_deg: float
    e_m: float | None
    n_m: float | None
    heading_deg: float
    camera_height_m: float
    camera_pitch_deg: float
    time_s: float
    intrinsics: IntrinsicsBody | None


@dataclass(frozen=True, kw_only=True)
class PushResult:
    """An accepted route push."""

    route_id: str
    revision: int
    result: RouteResult
    waypoint_count: int
    waypoint_index: int | None
    attempts: int


class GroundLink:
    """Async client of one ground agent.

    Parameters
    ----------
    base_url
        The agent, e.g. ``http://192.168.1.20:8080`` (the API lives under ``/v1``).
    token
        The shared token (``None`` only for an agent running without one on loopback).
    frame
        The mission's local frame; with it statuses and frames carry ENU positions.
    timeout_s
        Per-request timeout (connect, read, write), seconds.
    retries
        Extra attempts after a connection error, timeout or retryable 5xx.
    backoff_s, backoff_max_s
        First retry delay and its cap; delays double per attempt.
    auto_recover
        Re-send the installed route when a status shows the agent lost it.
    transport
        An httpx transport (tests); default: real sockets.
    sleep
        The sleep used between retries and stream polls (tests can inject one).
    """

    def __init__(
        self,
        base_url: str,
        *,
        token: str | None,
        frame: LocalFrame | None = None,
        timeout_s: float = 2.0,
        retries: int = 4,
        backoff_s: float = 0.1,
        backoff_max_s: float = 2.0,
        auto_recover: bool = True,
        transport: httpx.AsyncBaseTransport | None = None,
        sleep: Callable[[float], Awaitable[Any]] = asyncio.sleep,
    ) -> None:
        if retries < 0 or timeout_s <= 0 or backoff_s < 0 or backoff_max_s < backoff_s:
            raise ValueError("need retries >= 0, timeout_s > 0, 0 <= backoff_s <= backoff_max_s")
        self.base_url = base_url.rstrip("/")
        self.frame = frame
        self.retries = retries
        self.backoff_s = backoff_s
        self.backoff_max_s = backoff_max_s
        self.auto_recover = auto_recover
        self._sleep = sleep
        headers = {"Accept": "application/json"}
        if token is not None:
            headers["Authorization"] = f"Bearer {token}"
        self._client = httpx.AsyncClient(
            base_url=self.base_url + API_PREFIX,
            headers=headers,
            timeout=httpx.Timeout(timeout_s),
            transport=transport,
        )
        self._route: GroundRoute | None = None
        self._progress = 0
        self._boot_id: str | None = None
        #: How many times the link re-sent its route after the agent lost it.
        self.recoveries = 0

    # -- lifecycle ----------------------------------------------------------------------
    async def aclose(self) -> None:
        await self._client.aclose()

    async def __aenter__(self) -> GroundLink:
        return self

    async def __aexit__(self, *_: object) -> None:
        await self.aclose()

    @property
    def route(self) -> GroundRoute | None:
        """The route revision this link last installed on the agent."""
        return self._route

    # -- commands -----------------------------------------------------------------------
    async def push_route(self, route: GroundRoute, *, start_index: int = 0) -> PushResult:
        """Install ``route`` on the agent (retried; idempotent on id + revision).

        Parameters
        ----------
        start_index
            Waypoints before this index count as reached.

        Raises
        ------
        UploadRejected
            The agent refused it (older revision, invalid field …); ``item_index`` is the
            offending waypoint when the agent named one.
        LinkTimeout, LinkError
            No answer after the retries, or a bad token.
        """
        what = f"PUT {API_PREFIX}/route ({route.route_id} rev {route.revision})"
        log.info(
            "push route %s rev %d to %s: %d waypoints from index %d",
            route.route_id,
            route.revision,
            self.base_url,
            len(route),
            start_index,
        )
        resp, attempts = await self._request(
            "PUT", "/route", what=what, json=route.to_wire(start_index=start_index)
        )
        if resp.status_code != 200:
            raise self._refusal(resp, what, upload=True)
        body = self._parse(RouteAccepted, resp, what)
        same = self._route is not None and (
            (self._route.route_id, self._route.revision) == (route.route_id, route.revision)
        )
        if not (same and body.result is RouteResult.UNCHANGED):
            self._progress = start_index if body.waypoint_index is None else body.waypoint_index
        self._route = route
        log.info("route %s rev %d %s", route.route_id, route.revision, body.result.value)
        return PushResult(
            route_id=body.route_id,
            revision=body.revision,
            result=body.result,
            waypoint_count=body.waypoint_count,
            waypoint_index=body.waypoint_index,
            attempts=attempts,
        )

    async def hold(self) -> GroundStatus:
        """Stop the robot where it stands until :meth:`resume`."""
        log.info("hold %s", self.base_url)
        return await self._command("/hold")

    async def resume(self) -> GroundStatus:
        """Continue the route after :meth:`hold`."""
        log.info("resume %s", self.base_url)
        return await self._command("/resume")

    async def status(self) -> GroundStatus:
        """The robot's status now (re-sends the route first if the agent lost it)."""
        st = await self._fetch_status()
        if self._needs_resend(st):
            route = self._route
            assert route is not None
            log.warning(
                "agent at %s lost route %s rev %d (reports %s rev %s, boot %s): re-sending "
                "it from waypoint %d",
                self.base_url,
                route.route_id,
                route.revision,
                st.route_id,
                st.revision,
                st.boot_id,
                self._progress,
            )
            await self.push_route(route, start_index=self._progress)
            self.recoveries += 1
            st = await self._fetch_status()
        self._track(st)
        return st

    async def status_stream(self, rate_hz: float = 2.0) -> AsyncIterator[GroundStatus]:
        """Statuses polled at ``rate_hz`` (forever; stop iterating to stop polling).

        Raises :class:`~coglance.errors.LinkError` when the agent stays unreachable
        past the retries.
        """
        if not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {rate_hz}")
        period = 1.0 / rate_hz
        loop = asyncio.get_running_loop()
        next_t = loop.time()
        while True:
            yield await self.status()
            next_t += period
            delay = next_t - loop.time()
            if delay > 0:
                await self._sleep(delay)
            else:
                next_t = loop.time()

    async def wait_for(
        self,
        predicate: Callable[[GroundStatus], bool],
        *,
        timeout_s: float,
        rate_hz: float = 20.0,
        what: str = "the condition",
    ) -> GroundStatus:
        """Poll until ``predicate(status)`` holds; the status that satisfied it.

        Raises
        ------
        LinkTimeout
            If it does not hold within ``timeout_s``.
        """
        try:
            async with asyncio.timeout(timeout_s):
                async for st in self.status_stream(rate_hz):
                    if predicate(st):
                        return st
        except TimeoutError as exc:
            raise LinkTimeout(
                f"ground agent at {self.base_url}: {what} did not happen within {timeout_s} s"
            ) from exc
        raise AssertionError("unreachable")  # pragma: no cover

    async def latest_frame(self, *, encoding: str = "png") -> GroundFrame:
        """The latest camera frame and its pose.

        Raises
        ------
        CameraUnavailable
            If the agent has no camera.
        """
        import cv2

        what = f"GET {API_PREFIX}/frame"
        resp, _ = await self._request("GET", "/frame", what=what, params={"encoding": encoding})
        if resp.status_code != 200:
            raise self._refusal(resp, what, upload=False)
        body = self._parse(FrameBody, resp, what)
        data = np.frombuffer(base64.b64decode(body.data_b64), dtype=np.uint8)
        bgr = cv2.imdecode(data, cv2.IMREAD_COLOR)
        if bgr is None or bgr.shape[:2] != (body.height, body.width):
            raise LinkError(f"{what} from {self.base_url}: the image does not decode")
        e, n = self._en(body.lat_deg, body.lon_deg)
        pose = {k: getattr(body, k) for k in _FRAME_POSE}
        return GroundFrame(image=cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), e_m=e, n_m=n, **pose)

    # -- internals ------------------------------------------------------------------------
    async def _command(self, path: str) -> GroundStatus:
        what = f"POST {API_PREFIX}{path}"
        resp, _ = await self._request("POST", path, what=what)
        if resp.status_code != 200:
            raise self._refusal(resp, what, upload=False)
        st = self._to_status(self._parse(StatusBody, resp, what))
        self._track(st)
        return st

    async def _fetch_status(self) -> GroundStatus:
        what = f"GET {API_PREFIX}/status"
        resp, _ = await self._request("GET", "/status", what=what)
        if resp.status_code != 200:
            raise self._refusal(resp, what, upload=False)
        return self._to_status(self._parse(StatusBody, resp, what))

    def _needs_resend(self, st: GroundStatus) -> bool:
        r = self._route
        if not self.auto_recover or r is None:
            return False
        if st.route_id is None:
            return True
        return st.route_id == r.route_id and (st.revision is None or st.revision < r.revision)

    def _track(self, st: GroundStatus) -> None:
        if self._boot_id is not None and st.boot_id != self._boot_id:
            log.warning("agent at %s restarted (boot id %s)", self.base_url, st.boot_id)
        self._boot_id = st.boot_id
        r = self._route
        if (
            r is not None
            and (st.route_id, st.revision) == (r.route_id, r.revision)
            and st.waypoint_index is not None
        ):
            self._progress = max(self._progress, st.waypoint_index)

    def _en(self, lat: float | None, lon: float | None) -> tuple[float | None, float | None]:
        if self.frame is None or lat is None or lon is None:
            return None, None
        return self.frame.to_en(lat, lon)

    def _to_status(self, b: StatusBody) -> GroundStatus:
        e, n = self._en(b.lat_deg, b.lon_deg)
        return GroundStatus(e_m=e, n_m=n, **b.model_dump(exclude={"api_version"}))

    async def _request(
        self, method: str, path: str, *, what: str, **kwargs: Any
    ) -> tuple[httpx.Response, int]:
        """Send with retries; the response (any non-retryable status) and attempt count."""
        problem = ""
        timed_out = False
        for attempt in range(self.retries + 1):
            try:
                resp = await self._client.request(method, path, **kwargs)
            except httpx.TimeoutException as exc:
                problem, timed_out = f"timed out ({type(exc).__name__})", True
            except httpx.TransportError as exc:
                problem, timed_out = f"connection failed ({type(exc).__name__}: {exc})", False
            else:
                if resp.status_code < 500 or not _retryable(resp):
                    return resp, attempt + 1
                problem, timed_out = f"answered {resp.status_code}: {_message(resp)}", False
            if attempt < self.retries:
                delay = min(self.backoff_max_s, self.backoff_s * 2**attempt)
                log.warning(
                    "%s to %s %s; retry %d/%d in %.2f s",
                    what,
                    self.base_url,
                    problem,
                    attempt + 1,
                    self.retries,
                    delay,
                )
                await self._sleep(delay)
        message = f"{what} to {self.base_url} {problem} after {self.retries + 1} attempt(s)"
        raise LinkTimeout(message) if timed_out else LinkError(message)

    def _refusal(self, resp: httpx.Response, what: str, *, upload: bool) -> LinkError:
        err = _error_body(resp)
        code = err.error if err else f"http_{resp.status_code}"
        text = f"{what} refused by {self.base_url} ({resp.status_code} {code}): {_message(resp)}"
        if resp.status_code == 401:
            return LinkError(text + " — check the agent token")
        if code == "no_camera":
            return CameraUnavailable(text)
        if upload and 400 <= resp.status_code < 500:
            index = None
            if err is not None and err.field is not None:
                m = _WAYPOINT_FIELD.match(err.field)
                index = int(m.group(1)) if m else None
            return UploadRejected(text, result=code, item_index=index)
        return LinkError(text)

    def _parse(self, model: Any, resp: httpx.Response, what: str) -> Any:
        try:
            return model.model_validate_json(resp.content)
        except ValidationError as exc:
            raise LinkError(
                f"{what} to {self.base_url}: the answer is not a valid {model.__name__} ({exc})"
            ) from exc


def _error_body(resp: httpx.Response) -> ErrorBody | None:
    try:
        return ErrorBody.model_validate_json(resp.content)
    except ValidationError:
        return None


def _message(resp: httpx.Response) -> str:
    err = _error_body(resp)
    if err is not None:
        return err.message
    return resp.text[:200] or resp.reason_phrase


def _retryable(resp: httpx.Response) -> bool:
    err = _error_body(resp)
    return True if err is None else err.retryable
