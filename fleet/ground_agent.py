"""The ground agent: the HTTP program that runs on the quadruped's computer.

It serves the versioned, token-authenticated API the planner's
:class:`~fleet.ground_link.GroundLink` talks to, and drives the robot through a
:class:`GroundBackend`. The agent owns the protocol rules (authentication, validation,
idempotency, revision order); a backend only moves the robot. Endpoints (all under
``/v1``, all but the schema need ``Authorization: Bearer <token>``):

============================  ==========================================================
``PUT  /v1/route``            install a route revision (:class:`~fleet.ground_api.RouteBody`)
``GET  /v1/status``           state, position, heading, waypoint index, route, battery
``POST /v1/hold``             stop where the robot stands and hold until resumed
``POST /v1/resume``           continue the route
``GET  /v1/frame``            the latest camera frame and the pose it was taken from
``GET  /v1/openapi.json``     the OpenAPI schema (no token needed)
============================  ==========================================================

Route rules (:class:`RouteBook`): a route is identified by ``(route_id, revision)``.
Re-sending the installed revision is a no-op (``result: unchanged``); a newer revision
of the same route, or a route with another id, replaces it; an older revision, or the
installed revision with different waypoints, is refused with 409. A refused or invalid
request never touches the robot's current route.

Writing a backend for a real robot
----------------------------------
A backend implements :class:`GroundBackend` (``follow``, ``hold``, ``resume``,
``status``, ``latest_frame``, ``start``, ``close``). It receives only validated
:class:`~fleet.ground.GroundRoute` objects and must obey one contract on ``follow``:
the robot keeps moving and its next goal becomes ``route.waypoints[start_index]``;
waypoints before ``start_index`` are never visited. ``status().waypoint_index`` is the
first waypoint not yet reached (viewpoint waypoints count as reached after the turn
and the hold). Keep blocking SDK calls off the event loop (``asyncio.to_thread``).

* **Boston Dynamics Spot (GraphNav GPS).** Spot walks one GPS goal at a time on a map
  recorded *with GPS*: the robot must be localized on that map, and goals farther from
  the map than ``max_distance_from_map`` are refused by the robot. The adapter keeps a
  goal cursor at ``start_index`` and for each waypoint re-issues
  ``GraphNavClient.navigate_to_anchor(..., gps_navigation_params=GPSNavigationParams(
  goal_llh=LLH(latitude, longitude, height), goal_yaw=...), command_id=...)`` about
  twice a second with a short ``cmd_duration`` (so a lost link stops the robot), and
  polls ``navigation_feedback(command_id)``: ``STATUS_REACHED_GOAL`` advances the
  cursor; ``STATUS_LOST``/``STATUS_STUCK``/``STATUS_ROBOT_IMPAIRED`` become
  ``RobotState.FAULT`` with ``last_error``. Via waypoints go without ``goal_yaw``;
  viewpoints set ``goal_yaw`` from ``heading_deg`` (compass degrees, clockwise from
  north; convert to the SDK's yaw-around-up convention, counter-clockwise from east:
  ``radians(90 - heading_deg)``) and then stand for ``hold_s``. A new revision simply
  changes the next goal the loop sends — no stop in between. ``hold`` sends a stand
  command (or stops re-issuing, letting ``cmd_duration`` lapse); frames come from the
  image service with the body pose from the robot-state/GPS service.
* **ROS 2 Nav2 (``nav2_waypoint_follower``).** Nav2 takes the whole list at once: the
  ``follow_gps_waypoints`` action (``nav2_msgs/action/FollowGPSWaypoints``,
  ``geographic_msgs/GeoPose[] gps_poses`` plus ``goal_index``) or
  ``nav2_simple_commander``'s ``BasicNavigator.followGpsWaypoints``; the follower
  converts them to the map frame through ``robot_localization``'s ``fromLL`` service.
  Map each waypoint to a ``GeoPose`` (orientation: yaw ``radians(90 - heading_deg)``
  in ENU for viewpoints, the leg direction for via points), send ``goal_index =
  start_index``, and read ``feedback.current_waypoint`` as ``waypoint_index``. Nav2's
  ``WaitAtWaypoint`` executor waits the *same* time at every waypoint, so per-viewpoint
  holds need a custom ``WaypointTaskExecutor`` plugin (or one goal per leg). A new
  revision preempts the running goal with the new list (the follower accepts a new
  goal while one is active, without stopping the controller); ``hold`` cancels the
  goal, ``resume`` re-sends it from the current index.

No adapter for real hardware ships here: none could be tested on this machine. The
simulated backend (``sim.quadruped.SimQuadruped``) is the reference implementation.
"""

from __future__ import annotations

import asyncio
import base64
import dataclasses
import hashlib
import hmac
import logging
import uuid
from collections.abc import AsyncIterator, Awaitable, Callable, MutableMapping
from contextlib import asynccontextmanager
from dataclasses import dataclass
from typing import Annotated, Any, Literal, Protocol

import numpy as np
from fastapi import APIRouter, Depends, FastAPI, Query, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.security import HTTPBearer
from starlette.exceptions import HTTPException as StarletteHTTPException

from coglance.errors import CoGlanceError, PlanningError, UploadRejected
from coglance.fleet.ground import GroundRoute
from coglance.fleet.ground_api import (
    API_PREFIX,
    API_VERSION,
    ErrorBody,
    FrameBody,
    IntrinsicsBody,
    RobotState,
    RouteAccepted,
    RouteBody,
    RouteResult,
    StatusBody,
)

__all__ = [
    "MAX_BODY_BYTES",
    "AgentConfigError",
    "BackendStatus",
    "CameraFrame",
    "CameraIntrinsics",
    "GroundBackend",
    "NoCameraError",
    "RouteBook",
    "RouteRefused",
    "create_app",
]

log = logging.getLogger("coglance.ground_agent")

#: Largest request body accepted, bytes (a full 5000-waypoint route is ~1 MB).
MAX_BODY_BYTES = 4 * 1024 * 1024

_ASGIApp = Callable[
    [MutableMapping[str, Any], Callable[[], Awaitable[Any]], Callable[[Any], Awaitable[None]]],
    Awaitable[None],
]


class AgentConfigError(CoGlanceError):
    """The agent was configured in a way it refuses to run with (e.g. no token)."""


class NoCameraError(CoGlanceError):
    """The backend has no camera to take a frame with."""


class RouteRefused(UploadRejected):
    """The agent refused a route revision.

    Parameters
    ----------
    message
        Names the field and what would be valid.
    code
        Machine-readable reason (``stale_revision``, ``revision_conflict`` …).
    field
        The request field it is about.
    """

    def __init__(self, message: str, *, code: str, field: str | None = None) -> None:
        super().__init__(message, result=code)
        self.code = code
        self.field = field


@dataclass(frozen=True, kw_only=True)
class BackendStatus:
    """What a backend reports about the robot.

    ``waypoint_index`` is into the route last given to :meth:`GroundBackend.follow`
    (``None`` without one); position and heading are ``None`` without a fix.
    ``time_s`` is the backend's clock (simulated seconds for the simulator).
    """

    state: RobotState
    lat_deg: float | None
    lon_deg: float | None
    heading_deg: float | None
    speed_m_s: float
    waypoint_index: int | None
    battery_pct: float | None
    last_error: str | None
    time_s: float


@dataclass(frozen=True, kw_only=True)
class CameraIntrinsics:
    """Pinhole intrinsics, pixels."""

    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float


@dataclass(frozen=True, kw_only=True)
class CameraFrame:
    """A camera image and the pose it was taken from.

    Parameters
    ----------
    image
        RGB, shape ``(height, width, 3)``, ``uint8``.
    lat_deg, lon_deg, heading_deg
        Robot position (WGS84) and heading (degrees clockwise from north) at capture.
    camera_height_m, camera_pitch_deg
        Camera above ground, metres; pitch, degrees (negative = down).
    time_s
        Capture time on the backend's clock.
    intrinsics
        Pinhole intrinsics when known.
    """

    image: np.ndarray
    lat_deg: float
    lon_deg: float
    heading_deg: float
    camera_height_m: float
    camera_pitch_deg: float
    time_s: float
    intrinsics: CameraIntrinsics | None = None


class GroundBackend(Protocol):
    """What the agent needs from a robot (see the module docstring for adapters)."""

    #: Short name reported in the status (``"sim"``, ``"spot"``, ``"nav2"``).
    name: str

    async def start(self) -> None:
        """Called once when the agent starts serving."""

    async def close(self) -> None:
        """Called once when the agent shuts down gracefully."""

    async def follow(self, route: GroundRoute, *, start_index: int) -> None:
        """Make ``route`` the robot's route; next goal ``route.waypoints[start_index]``.

        ``start_index == len(route)`` means the route is already complete. Called only
        with validated routes the agent has decided to apply; the robot does not stop
        between the old route and the new one. While held, the robot stays held.
        """

    async def hold(self) -> None:
        """Stop where the robot stands and stay until :meth:`resume` (idempotent)."""

    async def resume(self) -> None:
        """Continue after :meth:`hold` (a no-op when not held)."""

    def status(self) -> BackendStatus:
        """The robot's state now (cheap; called on every status request)."""

    async def latest_frame(self) -> CameraFrame:
        """The latest camera frame; raise :class:`NoCameraError` without a camera."""


class RouteBook:
    """The agent's record of the installed route and the revision rules (pure)."""

    def __init__(self) -> None:
        self.route: GroundRoute | None = None
        self._digest: str | None = None

    def decide(self, route: GroundRoute) -> RouteResult:
        """Whether ``route`` would be applied or is already installed.

        Raises
        ------
        RouteRefused
            For an older revision of the installed route, or for the installed revision
            with different waypoints.
        """
        cur = self.route
        if cur is None or cur.route_id != route.route_id or route.revision > cur.revision:
            return RouteResult.APPLIED
        if route.revision < cur.revision:
            raise RouteRefused(
                f"revision: {route.revision} is older than the installed revision "
                f"{cur.revision} of route {cur.route_id!r}; send revision >= {cur.revision}",
                code="stale_revision",
                field="revision",
            )
        if route.digest() != self._digest:
            raise RouteRefused(
                f"revision: revision {route.revision} of route {cur.route_id!r} is already "
                "installed with different waypoints; a changed route needs revision "
                f"{cur.revision + 1} or higher",
                code="revision_conflict",
                field="revision",
            )
        return RouteResult.UNCHANGED

    def commit(self, route: GroundRoute) -> None:
        self.route = route
        self._digest = route.digest()


class _ApiError(Exception):
    def __init__(
        self,
        status: int,
        code: str,
        message: str,
        *,
        field: str | None = None,
        retryable: bool = False,
        headers: dict[str, str] | None = None,
    ) -> None:
        super().__init__(message)
        self.status = status
        self.body = ErrorBody(error=code, message=message, field=field, retryable=retryable)
        self.headers = headers


_HTTP_CODES = {
    400: "bad_request",
    401: "unauthorized",
    404: "not_found",
    405: "method_not_allowed",
    411: "length_required",
    413: "body_too_large",
    415: "unsupported_media_type",
}


def create_app(
    backend: GroundBackend,
    *,
    token: str | None,
    robot_id: str | None = None,
    boot_id: str | None = None,
    max_body_bytes: int = MAX_BODY_BYTES,
) -> FastAPI:
    """Build the agent's ASGI application around a backend.

    Parameters
    ----------
    backend
        Drives the robot; started and closed with the application's lifespan.
    token
        The shared secret clients send as ``Authorization: Bearer <token>``; ``None``
        turns authentication off (only allowed on loopback, see
        :func:`fleet.ground_server.check_listen_address`).
    robot_id
        When given, routes for another ``robot_id`` are refused.
    boot_id
        Reported in every status; a fresh random id by default, so a client can tell
        that the agent restarted.
    max_body_bytes
        Larger request bodies get 413 before they are parsed.

    Returns
    -------
    fastapi.FastAPI
        With its OpenAPI schema at ``/v1/openapi.json``.
    """
    if token is not None:
        token = token.strip()
        if not token or not token.isascii() or not token.isprintable() or " " in token:
            raise AgentConfigError(
                "the agent token must be a non-empty string of printable ASCII characters "
                "without spaces (e.g. from `python -c 'import secrets; "
                "print(secrets.token_urlsafe(32))'`)"
            )
    boot = boot_id or uuid.uuid4().hex
    book = RouteBook()
    route_lock = asyncio.Lock()
    token_digest = None if token is None else hashlib.sha256(token.encode()).digest()

    @asynccontextmanager
    async def lifespan(_: FastAPI) -> AsyncIterator[None]:
        await backend.start()
        log.info("ground agent up: backend %s, boot id %s", backend.name, boot)
        try:
            yield
        finally:
            await backend.close()

    app = FastAPI(
        title="Co-GLANCE ground agent",
        version=str(API_VERSION),
        description="GPS waypoint routes for a quadruped; see docs/ground.md in the project.",
        openapi_url=f"{API_PREFIX}/openapi.json",
        docs_url=None,
        redoc_url=None,
        lifespan=lifespan,
    )
    app.state.backend = backend
    app.state.route_book = book
    app.state.boot_id = boot

    # The token is checked by _TokenGate before anything reads the body (so a bad body
    # without a token is a 401, not a 422); the dependency only declares the scheme in
    # the OpenAPI schema.
    bearer = HTTPBearer(auto_error=False, description="the agent's shared token")

    errors: dict[int | str, dict[str, Any]] = {
        401: {"model": ErrorBody, "description": "missing or wrong token"},
        422: {"model": ErrorBody, "description": "invalid request; field names the culprit"},
    }
    router = APIRouter(prefix=API_PREFIX, dependencies=[Depends(bearer)], responses=errors)

    def status_body() -> StatusBody:
        robot = dataclasses.asdict(backend.status())
        r = book.route
        if r is None:
            robot["waypoint_index"] = None
        return StatusBody(
            backend=backend.name,
            boot_id=boot,
            robot_id=robot_id,
            route_id=None if r is None else r.route_id,
            revision=None if r is None else r.revision,
            waypoint_count=None if r is None else len(r),
            **robot,
        )

    @router.put(
        "/route",
        response_model=RouteAccepted,
        responses={409: {"model": ErrorBody, "description": "older or conflicting revision"}},
        summary="Install a route revision (idempotent on route_id + revision)",
    )
    async def put_route(body: RouteBody) -> RouteAccepted:
        if body.start_index > len(body.waypoints):
            raise _ApiError(
                422,
                "invalid_request",
                f"start_index: {body.start_index} is past the last waypoint; it must be in "
                f"[0, {len(body.waypoints)}]",
                field="start_index",
            )
        if robot_id is not None and body.robot_id != robot_id:
            raise _ApiError(
                422,
                "invalid_request",
                f"robot_id: this agent drives {robot_id!r}, not {body.robot_id!r}",
                field="robot_id",
            )
        try:
            route = body.to_route()
        except PlanningError as exc:
            raise _ApiError(422, "invalid_request", str(exc), field="waypoints") from exc
        async with route_lock:
            try:
                result = book.decide(route)
            except RouteRefused as exc:
                log.info("route %s rev %d refused: %s", route.route_id, route.revision, exc)
                raise _ApiError(409, exc.code, str(exc), field=exc.field) from exc
            if result is RouteResult.APPLIED:
                try:
                    await backend.follow(route, start_index=body.start_index)
                except Exception as exc:
                    log.exception("the backend failed to take route %s", route.route_id)
                    raise _ApiError(
                        500,
                        "backend_error",
                        f"the robot did not take the route: {type(exc).__name__}: {exc}",
                        retryable=True,
                    ) from exc
                book.commit(route)
                log.info(
                    "route %s rev %d applied: %d waypoints from index %d",
                    route.route_id,
                    route.revision,
                    len(route),
                    body.start_index,
                )
            index = backend.status().waypoint_index
        return RouteAccepted(
            route_id=route.route_id,
            revision=route.revision,
            result=result,
            waypoint_count=len(route),
            waypoint_index=index,
        )

    @router.get("/status", response_model=StatusBody, summary="The robot's state now")
    async def get_status() -> StatusBody:
        return status_body()

    @router.post("/hold", response_model=StatusBody, summary="Stop and hold (idempotent)")
    async def post_hold() -> StatusBody:
        log.info("hold")
        await backend.hold()
        return status_body()

    @router.post("/resume", response_model=StatusBody, summary="Continue (idempotent)")
    async def post_resume() -> StatusBody:
        log.info("resume")
        await backend.resume()
        return status_body()

    @router.get(
        "/frame",
        response_model=FrameBody,
        responses={503: {"model": ErrorBody, "description": "no camera attached"}},
        summary="The latest camera frame and its pose",
    )
    async def get_frame(
        encoding: Literal["png", "jpeg"] = "png",
        quality: Annotated[int, Query(ge=1, le=100, description="JPEG quality")] = 90,
    ) -> FrameBody:
        try:
            frame = await backend.latest_frame()
        except NoCameraError as exc:
            raise _ApiError(503, "no_camera", str(exc), retryable=False) from exc
        except Exception as exc:
            log.exception("the camera failed")
            raise _ApiError(
                500,
                "camera_error",
                f"the camera failed: {type(exc).__name__}: {exc}",
                retryable=True,
            ) from exc
        try:
            data = await asyncio.to_thread(_encode_image, frame.image, encoding, quality)
        except CoGlanceError as exc:
            raise _ApiError(500, "camera_error", str(exc)) from exc
        k = frame.intrinsics
        return FrameBody(
            encoding=encoding,
            width=int(frame.image.shape[1]),
            height=int(frame.image.shape[0]),
            data_b64=base64.b64encode(data).decode("ascii"),
            lat_deg=frame.lat_deg,
            lon_deg=frame.lon_deg,
            heading_deg=frame.heading_deg,
            camera_height_m=frame.camera_height_m,
            camera_pitch_deg=frame.camera_pitch_deg,
            time_s=frame.time_s,
            intrinsics=None
            if k is None
            else IntrinsicsBody(fx_px=k.fx_px, fy_px=k.fy_px, cx_px=k.cx_px, cy_px=k.cy_px),
            boot_id=boot,
        )

    app.include_router(router)
    _install_error_handlers(app)
    app.add_middleware(_BodyLimit, max_bytes=max_body_bytes)
    # Added last = outermost: authentication comes before everything else.
    app.add_middleware(_TokenGate, token_digest=token_digest, open_paths={app.openapi_url})
    return app


def _error_response(err: _ApiError) -> JSONResponse:
    return JSONResponse(
        err.body.model_dump(mode="json"), status_code=err.status, headers=err.headers
    )


def _field_of(loc: tuple[Any, ...]) -> str:
    parts = list(loc)
    if parts and parts[0] in ("body", "query", "path", "header"):
        parts = parts[1:]
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += f".{p}" if out else str(p)
    return out or "body"


def _describe(err: dict[str, Any]) -> tuple[str, str]:
    field = _field_of(tuple(err.get("loc", ())))
    kind = err.get("type", "")
    msg = str(err.get("msg", "invalid"))
    if kind == "json_invalid":
        return "body", f"body: not valid JSON ({err.get('ctx', {}).get('error', msg)})"
    if kind == "missing" and field == "body":
        return "body", "body: a JSON object is required"
    msg = msg.removeprefix("Value error, ")
    value = err.get("input")
    got = ""
    if kind != "missing" and (value is None or isinstance(value, bool | int | float | str)):
        text = repr(value)
        got = f", got {text[:40]}{'…' if len(text) > 40 else ''}"
    return field, f"{field}: {msg}{got}"


def _install_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(_ApiError)
    async def api_error(_: Request, exc: _ApiError) -> JSONResponse:
        return _error_response(exc)

    @app.exception_handler(RequestValidationError)
    async def invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        described = [_describe(e) for e in exc.errors()] or [("body", "body: invalid request")]
        field, message = described[0]
        if len(described) > 1:
            message += f" (and {len(described) - 1} more problem(s))"
        return _error_response(_ApiError(422, "invalid_request", message, field=field))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(_: Request, exc: StarletteHTTPException) -> JSONResponse:
        code = _HTTP_CODES.get(exc.status_code, f"http_{exc.status_code}")
        headers = None if exc.headers is None else dict(exc.headers)
        err = _ApiError(exc.status_code, code, str(exc.detail), headers=headers)
        return _error_response(err)

    @app.exception_handler(Exception)
    async def crashed(_: Request, exc: Exception) -> JSONResponse:
        log.exception("request failed inside the agent")
        err = _ApiError(
            500, "internal_error", f"the agent failed: {type(exc).__name__}: {exc}", retryable=True
        )
        return _error_response(err)


def _encode_image(image: np.ndarray, encoding: str, quality: int) -> bytes:
    import cv2

    if not (
        isinstance(image, np.ndarray)
        and image.dtype == np.uint8
        and image.ndim == 3
        and image.shape[2] == 3
        and image.shape[0] > 0
        and image.shape[1] > 0
    ):
        shape = getattr(image, "shape", None)
        dtype = getattr(image, "dtype", None)
        raise CoGlanceError(
            f"the camera returned an image of shape {shape} and dtype {dtype}; expected RGB "
            "uint8 of shape (height, width, 3)"
        )
    bgr = cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR)
    if encoding == "png":
        ok, buf = cv2.imencode(".png", bgr)
    else:
        ok, buf = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise CoGlanceError(f"could not encode the camera frame as {encoding}")
    return buf.tobytes()


class _TokenGate:
    """401 for every request without the right bearer token (constant-time compare)."""

    def __init__(
        self, app: _ASGIApp, *, token_digest: bytes | None, open_paths: set[str | None]
    ) -> None:
        self.app = app
        self.token_digest = token_digest
        self.open_paths = open_paths

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if (
            scope["type"] != "http"
            or self.token_digest is None
            or scope.get("path") in self.open_paths
        ):
            await self.app(scope, receive, send)
            return
        header = dict(scope.get("headers") or []).get(b"authorization", b"")
        scheme, _, credentials = header.decode("latin-1").partition(" ")
        if scheme.lower() != "bearer" or not credentials.strip():
            message = "Authorization: a bearer token is required (Authorization: Bearer <token>)"
        else:
            given = hashlib.sha256(credentials.strip().encode("latin-1")).digest()
            if hmac.compare_digest(given, self.token_digest):
                await self.app(scope, receive, send)
                return
            message = "Authorization: the bearer token is wrong"
        err = _ApiError(
            401,
            "unauthorized",
            message,
            field="Authorization",
            headers={"WWW-Authenticate": "Bearer"},
        )
        await _error_response(err)(scope, receive, send)


class _BodyLimit:
    """Refuse request bodies over a size limit with 413 before anything parses them."""

    def __init__(self, app: _ASGIApp, *, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers") or []).get(b"content-length")
        if declared is not None:
            try:
                too_big = int(declared) > self.max_bytes
            except ValueError:
                too_big = False
            if too_big:
                await self._refuse(send)
                return
        chunks: list[bytes] = []
        size = 0
        more = True
        while more:
            message = await receive()
            if message["type"] != "http.request":
                break
            chunk = message.get("body", b"")
            size += len(chunk)
            if size > self.max_bytes:
                await self._refuse(send)
                return
            chunks.append(chunk)
            more = message.get("more_body", False)
        body = b"".join(chunks)
        replayed = False

        async def replay() -> Any:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _refuse(self, send: Any) -> None:
        err = _ApiError(
            413,
            "body_too_large",
            f"body: the request body is larger than {self.max_bytes} bytes",
            field="body",
        )
        await _error_response(err)({"type": "http"}, _no_receive, send)


async def _no_receive() -> dict[str, Any]:
    return {"type": "http.disconnect"}
