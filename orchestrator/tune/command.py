"""``robotrack tune``: serve the tuning page (:mod:`.app`) until Ctrl-C (exit status 130, as every
command stopped by Ctrl-C: docs/errors.md)."""

from __future__ import annotations

import ipaddress
import signal
import socket
import sys
from dataclasses import replace
from pathlib import Path

from ..errors import Interrupted, ScenarioError, UsageError
from ..system.description import default_system
from ..system.scenario import load_scenario
from .model import PLANTS, Settings

_SERVO = ("kp", "kd", "ki", "gain_convention")
_TRAJECTORY = (
    "shaper", "smoother_time_constant", "shaper_frequency", "shaper_damping",
    "distance", "max_velocity", "max_acceleration", "max_jerk",
)  # fmt: skip


def settings_from_scenario(path: str | Path) -> Settings:
    """The page's starting settings from a scenario file (what it sets; the rest stays the paper's)."""
    system, experiment = load_scenario(path)
    settings = Settings(step_size=experiment.step_size, algorithm=experiment.algorithm)
    names = system.names()
    for needed in ("trajectory", "servo", "plant"):
        if needed not in names:
            raise ScenarioError(f"{path}: the tuning page needs the default system's {needed!r} instance")
    plant = system.component("plant").fmu
    kinds = {model: key for key, model in PLANTS.items()}
    if plant not in kinds:
        raise ScenarioError(
            f"{path}: components.plant fmu = {str(plant)!r}; the tuning page runs the built-in "
            f"{' or '.join(PLANTS.values())}"
        )
    values = {"plant": kinds[plant]}
    for instance, keys in (("servo", _SERVO), ("trajectory", _TRAJECTORY)):
        parameters = system.component(instance).parameters
        values.update({key: parameters[key] for key in keys if key in parameters})
    # the rest of the plant and the servo (your own track's identified a1, a2, friction, its servo chain)
    servo, default = system.component("servo").parameters, default_system().component("servo").parameters
    values["servo_parameters"] = tuple(
        (k, v) for k, v in servo.items() if k not in _SERVO and (k not in default or default[k] != v)
    )
    if plant == "TrackPlant":
        values["plant_parameters"] = tuple(system.component("plant").parameters.items())
    if values.get("shaper") is None and "smoother_time_constant" in values:
        values["shaper"] = "smoother" if values["smoother_time_constant"] > 0 else "none"
    return replace(settings, **values)


def check_address(host: str, port: int) -> str | None:
    """Why ``host:port`` cannot be served, or None."""
    if not 0 <= port < 65536:
        return f"--port {port}: a TCP port is 1 to 65535 (0: any free one)"
    if host != "localhost":
        try:
            ipaddress.ip_address(host)
        except ValueError:
            return f"--host {host!r}: an IP address (127.0.0.1; 0.0.0.0 for every interface) or localhost"
    return None


def free_port(host: str) -> int:
    """A port that is free on ``host`` now (the system's choice, as for a bind to port 0)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.bind((host, 0))
        return probe.getsockname()[1]


def command_tune(args) -> int:
    problem = check_address(args.host, args.port)
    if problem:
        raise UsageError(problem)
    if args.port == 0:
        try:
            args.port = free_port(args.host)
        except OSError as exc:
            raise UsageError(f"--host {args.host!r}: cannot listen there ({exc.strerror})") from None
    initial = settings_from_scenario(args.scenario) if args.scenario else Settings()
    local = args.host in ("127.0.0.1", "localhost", "::1")
    if not local:
        print(
            f"robotrack tune: warning: listening on {args.host}: the page has no authentication; anyone who "
            "can reach this address can run simulations on this machine",
            file=sys.stderr,
        )
    import panel as pn

    from .app import create_page

    origins = [f"{args.host}:{args.port}"] + (
        [f"localhost:{args.port}", f"127.0.0.1:{args.port}"] if local else []
    )
    if not local:
        origins = ["*"]
    url = f"http://{'127.0.0.1' if args.host == '0.0.0.0' else args.host}:{args.port}/"
    print(f"robotrack tune: serving {url} (Ctrl-C to stop)", flush=True)
    before = signal.getsignal(signal.SIGINT)
    server = pn.serve(
        {"/": lambda: create_page(initial, native=args.native)},
        port=args.port,
        address=args.host,
        websocket_origin=origins,
        show=not args.no_browser,
        title="robotrack tune",
        verbose=False,
        start=False,
    )
    stopped_by: list[int] = []

    def stop(signum, frame):  # Panel's own SIGINT handler stops the server without a word: ours says why
        stopped_by.append(signum)
        server.io_loop.asyncio_loop.call_soon_threadsafe(server.io_loop.stop)

    signal.signal(signal.SIGINT, stop)
    try:
        server.start()
        server.io_loop.start()
    finally:
        signal.signal(signal.SIGINT, before)
    if stopped_by:  # Ctrl-C, the way to stop it: exit status 130, as for every command stopped by Ctrl-C
        error = Interrupted()
        error.kept = "the server stopped (a page's settings and rows are its downloads: nothing else to keep)"
        raise error
    print("robotrack tune: stopped", flush=True)  # SIGTERM
    return 0
