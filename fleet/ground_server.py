"""Serving the ground agent with uvicorn: address and token checks, in-process servers.

* :func:`serve` runs an agent in the foreground (``coglance ground-agent``).
* :class:`AgentServer` runs one in a background thread of the current process (the
  mission controller's simulated robot, tests, benchmarks): it binds its own socket
  (port 0 picks a free one), reports its base URL, stops cleanly, can be killed without
  a graceful shutdown and restarted on the same port.

The agent refuses to listen on a non-loopback address without a token
(:func:`check_listen_address`): anyone on the WiFi could otherwise drive the robot.
"""

from __future__ import annotations

import asyncio
import ipaddress
import logging
import os
import secrets
import signal
import socket
import stat
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import uvicorn

from coglance.errors import LinkError, LinkTimeout
from coglance.fleet.ground_agent import AgentConfigError

__all__ = [
    "AgentServer",
    "check_listen_address",
    "format_base_url",
    "is_loopback",
    "new_token",
    "parse_listen",
    "read_token_file",
    "serve",
]

log = logging.getLogger("coglance.ground_agent")

AppFactory = Callable[[], Any]


def parse_listen(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (IPv6 as ``[::1]:8080``) → ``(host, port)``; port 0 = any free port.

    Raises
    ------
    AgentConfigError
        If the text is not ``HOST:PORT`` with a port in ``[0, 65535]``.
    """
    host, sep, port_text = text.rpartition(":")
    if not sep or not host:
        raise AgentConfigError(f"--listen {text!r}: expected HOST:PORT, e.g. 127.0.0.1:8080")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    try:
        port = int(port_text)
    except ValueError:
        port = -1
    if not 0 <= port <= 65535:
        raise AgentConfigError(f"--listen {text!r}: the port must be an integer in [0, 65535]")
    return host, port


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (``127.0.0.0/8``, ``::1``, ``localhost``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False  # a host name: could resolve to anything


def check_listen_address(host: str, token: str | None) -> None:
    """Refuse to serve a non-loopback address without a token.

    Raises
    ------
    AgentConfigError
        Naming the address and how to give a token.
    """
    if token is None and not is_loopback(host):
        raise AgentConfigError(
            f"refusing to listen on {host!r} without a token: anyone on that network could "
            "drive the robot; give --token-file PATH, or listen on 127.0.0.1"
        )


def read_token_file(path: str | os.PathLike[str]) -> str:
    """The shared token: the file's content without surrounding whitespace.

    Raises
    ------
    AgentConfigError
        If the file cannot be read or is empty. A file others can read only warns.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="ascii").strip()
        mode = p.stat().st_mode
    except (OSError, UnicodeDecodeError) as exc:
        raise AgentConfigError(f"{p}: cannot read the token file ({exc})") from exc
    if not text:
        raise AgentConfigError(f"{p}: the token file is empty; put the shared secret in it")
    if mode & (stat.S_IRGRP | stat.S_IROTH):
        log.warning("%s: the token file is readable by other users; chmod 600 it", p)
    return text


def new_token() -> str:
    """A fresh random token (256 bits, URL-safe)."""
    return secrets.token_urlsafe(32)


def format_base_url(host: str, port: int) -> str:
    """``http://host:port`` with IPv6 hosts bracketed."""
    return f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    # Accepted connections inherit this on Linux. Without it a response written as
    # headers + body waits for the client's delayed ACK: ~40 ms per request on loopback.
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise LinkError(f"ground agent cannot listen on {host}:{port}: {exc}") from exc
    sock.listen(128)
    sock.set_inheritable(True)
    return sock


def _config(app: Any) -> uvicorn.Config:
    # log_config=None: logging is the CLI's business, uvicorn must not reconfigure it.
    return uvicorn.Config(
        app,
        log_config=None,
        access_log=False,
        lifespan="on",
        timeout_graceful_shutdown=2,
    )


def serve(
    app: Any,
    *,
    host: str,
    port: int,
    token: str | None,
    on_ready: Callable[[str], None] | None = None,
) -> None:
    """Serve ``app`` in the foreground until SIGINT/SIGTERM.

    Parameters
    ----------
    on_ready
        Called with the base URL once the socket listens (port 0 resolved).
    """
    check_listen_address(host, token)
    sock = _bind(host, port)
    url = format_base_url(host, sock.getsockname()[1])
    if on_ready is not None:
        on_ready(url)
    # uvicorn shuts down gracefully on SIGTERM and then re-raises the signal; a quiet
    # handler in its place makes that a clean exit (status 0) instead of a kill.
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGTERM, _quiet) if main else None
    try:
        uvicorn.Server(_config(app)).run(sockets=[sock])
    finally:
        if main:
            signal.signal(signal.SIGTERM, previous)


def _quiet(signum: int, _frame: object) -> None:
    log.info("ground agent stopped by signal %d", signum)


class AgentServer:
    """A ground agent served from a background thread of this process.

    Parameters
    ----------
    app_factory
        Builds a fresh application (and its backend) for every (re)start.
    host, port
        Where to listen; port 0 picks a free port, kept across restarts.
    token
        The token the application was built with (reported to callers; checked here
        against the address).
    """

    def __init__(
        self,
        app_factory: AppFactory,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        token: str | None,
    ) -> None:
        check_listen_address(host, token)
        self._factory = app_factory
        self.host = host
        self.port = port
        self.token = token
        self.app: Any = None
        self._server: uvicorn.Server | None = None
        self._thread: threading.Thread | None = None
        self._failure: BaseException | None = None
        self._loop: asyncio.AbstractEventLoop | None = None

    @property
    def base_url(self) -> str:
        return format_base_url(self.host, self.port)

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def start(self, *, timeout_s: float = 10.0) -> AgentServer:
        """Bind, start serving, and return once the agent answers requests.

        Raises
        ------
        LinkError
            If the address cannot be bound or the agent fails to start.
        LinkTimeout
            If it is not up within ``timeout_s``.
        """
        if self.running:
            raise LinkError(f"ground agent at {self.base_url} is already running")
        sock = _bind(self.host, self.port)
        self.port = sock.getsockname()[1]
        self.app = self._factory()
        server = uvicorn.Server(_config(self.app))
        self._server = server
        self._failure = None

        def run() -> None:
            try:
                asyncio.run(self._serve(server, sock))
            except BaseException as exc:  # SystemExit from a failed lifespan, too
                self._failure = exc
            finally:
                sock.close()

        self._thread = threading.Thread(target=run, name=f"ground-agent:{self.port}", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not server.started:
            if not self._thread.is_alive():
                raise LinkError(
                    f"ground agent at {self.base_url} failed to start: {self._failure!r}"
                )
            if time.monotonic() > deadline:
                self.kill()
                raise LinkTimeout(f"ground agent at {self.base_url} not up after {timeout_s} s")
            time.sleep(0.005)
        return self

    async def _serve(self, server: uvicorn.Server, sock: socket.socket) -> None:
        self._loop = asyncio.get_running_loop()
        await server.serve(sockets=[sock])

    def stop(self, *, timeout_s: float = 10.0) -> None:
        """Graceful shutdown: finish open requests, close the backend."""
        self._shutdown(timeout_s=timeout_s)

    def kill(self, *, timeout_s: float = 10.0) -> None:
        """Like a crash, for clients: every open connection is reset at once, requests in
        flight get no answer, and the agent's state (route, boot id) is gone."""
        server, loop = self._server, self._loop
        if server is not None and loop is not None and self.running:

            def abort() -> None:
                for conn in list(server.server_state.connections):
                    transport = getattr(conn, "transport", None)
                    if transport is not None:
                        transport.abort()

            loop.call_soon_threadsafe(abort)
        self._shutdown(timeout_s=timeout_s)

    def restart(self, app_factory: AppFactory | None = None, *, timeout_s: float = 10.0) -> None:
        """Start again on the same port with a fresh application (after stop or kill)."""
        if self.running:
            self.kill()
        if app_factory is not None:
            self._factory = app_factory
        self.start(timeout_s=timeout_s)

    def _shutdown(self, *, timeout_s: float) -> None:
        server, thread = self._server, self._thread
        if server is None or thread is None:
            return
        server.should_exit = True
        thread.join(timeout_s)
        if thread.is_alive():
            server.force_exit = True
            thread.join(timeout_s)
        self._thread = None

    def __enter__(self) -> AgentServer:
        if not self.running:
            self.start()
        return self

    def __exit__(self, *_: object) -> None:
        self.stop()
