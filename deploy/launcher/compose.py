"""The compose file as the launcher sees it: parsed, interpolated, validated into frozen dataclasses.

Only what running local processes needs is modelled (command, environment, depends_on, restart,
healthcheck, profiles, working_dir, stop_signal, stop_grace_period); keys that only mean something to
docker (image, build, network_mode, ports, ...) are accepted and ignored; any other key is a ComposeError
naming it, so a typo never silently changes what runs. `x-*` extension keys are allowed everywhere;
`x-mirrorfield` holds the launcher's own settings (see `LauncherSettings`).
"""

from __future__ import annotations

import graphlib
import shlex
import signal
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from deploy.launcher.errors import ComposeError
from deploy.launcher.health import Healthcheck, parse_healthcheck
from deploy.launcher.values import interpolate_tree, parse_duration

_LAUNCHER_KEYS = {"command", "entrypoint", "environment", "depends_on", "restart", "healthcheck",
                  "profiles", "working_dir", "stop_signal", "stop_grace_period"}
_DOCKER_ONLY_KEYS = {"image", "build", "network_mode", "networks", "ports", "expose", "volumes",
                     "container_name", "init", "labels", "tty", "stdin_open", "shm_size", "ipc", "user",
                     "hostname", "extra_hosts", "pull_policy", "platform", "deploy", "logging"}
_TOP_KEYS = {"name", "services", "version", "networks", "volumes", "configs", "secrets"}
_CONDITIONS = ("service_started", "service_healthy", "service_completed_successfully")
_RESTART_MODES = ("no", "always", "on-failure", "unless-stopped")


@dataclass(frozen=True)
class RestartPolicy:
    """compose `restart`: "no", "always", "on-failure[:max_retries]", "unless-stopped" (= always here)."""

    mode: str = "no"
    max_retries: int | None = None

    def should_restart(self, exit_code: int, restarts_so_far: int) -> bool:
        """Whether a process that exited with `exit_code` (negative: killed by that signal) runs again."""
        if self.mode in ("always", "unless-stopped"):
            return True
        if self.mode == "on-failure" and exit_code != 0:
            return self.max_retries is None or restarts_so_far < self.max_retries
        return False


@dataclass(frozen=True)
class Backoff:
    """Delay before restart n (0-based): initial * 2**n, capped at `maximum`; the count resets once a
    process has run for `reset_after` seconds. Docker doubles from 100 ms to 1 min; we start at 0.5 s
    (a crashing Python service costs about 0.5 s of CPU to start, so this keeps a crash loop under half a
    core on a 2-core machine) and cap at 30 s so a recovered dependency is picked up within half a minute."""

    initial: float = 0.5
    maximum: float = 30.0
    reset_after: float = 10.0

    def delay(self, n: int) -> float:
        return min(self.maximum, self.initial * 2.0 ** max(0, n))


@dataclass(frozen=True)
class Dependency:
    """compose `depends_on` entry; `required: false`: brought in only while one of its profiles is active
    (a host whose router or hub runs elsewhere leaves those profiles out)."""

    service: str
    condition: str = "service_started"
    required: bool = True


@dataclass(frozen=True)
class Service:
    name: str
    command: tuple[str, ...]
    environment: tuple[tuple[str, str], ...] = ()
    depends_on: tuple[Dependency, ...] = ()
    restart: RestartPolicy = RestartPolicy()
    healthcheck: Healthcheck | None = None
    profiles: tuple[str, ...] = ()
    working_dir: Path = Path(".")
    stop_signal: int = int(signal.SIGTERM)
    stop_grace_period: float = 10.0

    @property
    def env(self) -> dict[str, str]:
        return dict(self.environment)


@dataclass(frozen=True)
class LauncherSettings:
    """`x-mirrorfield`: `bus` (the MF_* variables the launcher uses to watch liveliness; usually the same
    anchor the services' environment uses), `restart_backoff` {initial, max, reset_after} and
    `default_profiles` (profiles active when `up` is given neither --only nor --profile)."""

    bus: tuple[tuple[str, str], ...] = ()
    backoff: Backoff = Backoff()
    default_profiles: tuple[str, ...] = ()


@dataclass(frozen=True)
class Compose:
    name: str
    project_dir: Path
    services: Mapping[str, Service]
    settings: LauncherSettings = field(default_factory=LauncherSettings)
    data: Mapping[str, Any] = field(default_factory=dict, repr=False)  # the interpolated tree
    missing_variables: frozenset[str] = frozenset()

    def bus_env(self) -> dict[str, str]:
        """x-mirrorfield.bus as environment for the launcher's own bus, relative paths made absolute."""
        env = dict(self.settings.bus)
        if env.get("MF_ZENOH_CONFIG") and not Path(env["MF_ZENOH_CONFIG"]).is_absolute():
            env["MF_ZENOH_CONFIG"] = str(self.project_dir / env["MF_ZENOH_CONFIG"])
        return env

    def select(self, only: Iterable[str] = (), profiles: Iterable[str] | None = None,
               deps: bool = True) -> tuple[str, ...]:
        """The services `up` starts, in start order: `only` (names) or those whose profiles are active
        (no profiles = always), plus everything they depend on (as `docker compose up NAME` does), except
        a `required: false` dependency whose profiles are all inactive (compose: it is left out), unless
        `deps` is False (`up --no-deps NAME`: exactly the named services)."""
        only = [n for n in only if n]
        for name in only:
            if name not in self.services:
                raise ComposeError(f"--only: no service {name!r} in {self.name} "
                                   f"(services: {', '.join(self.services)})")
        active = set(self.settings.default_profiles if profiles is None else profiles)
        chosen = set(only) if only else {n for n, s in self.services.items()
                                         if not s.profiles or active & set(s.profiles)}
        todo = list(chosen) if deps or not only else []
        while todo:
            for dep in self.services[todo.pop()].depends_on:
                wanted = dep.required or self._active(dep.service, active)
                if dep.service not in chosen and wanted:
                    chosen.add(dep.service)
                    todo.append(dep.service)
        return tuple(n for n in self.start_order() if n in chosen)

    def _active(self, name: str, active: set[str]) -> bool:
        profiles = self.services[name].profiles
        return not profiles or bool(active & set(profiles))

    def start_order(self) -> tuple[str, ...]:
        """All services, each after everything it depends on (ties in file order)."""
        sorter = graphlib.TopologicalSorter({n: [d.service for d in s.depends_on]
                                             for n, s in self.services.items()})
        try:
            sorter.prepare()
        except graphlib.CycleError as exc:
            raise ComposeError(f"depends_on: dependency cycle {' -> '.join(exc.args[1])}") from exc
        order: list[str] = []
        position = {n: i for i, n in enumerate(self.services)}
        while sorter.is_active():
            ready = sorted(sorter.get_ready(), key=position.__getitem__)
            order.extend(ready)
            sorter.done(*ready)
        return tuple(order)


def load(path: Path, env: Mapping[str, str]) -> Compose:
    """Read, interpolate (from `env`) and validate a compose file."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise ComposeError(f"{path}: cannot read: {exc}") from exc
    except yaml.YAMLError as exc:
        raise ComposeError(f"{path}: not valid YAML: {exc}") from exc
    missing: set[str] = set()
    data = interpolate_tree(raw, env, "", missing)
    return from_data(data, path.resolve().parent, frozenset(missing))


def from_data(data: Any, project_dir: Path, missing: frozenset[str] = frozenset()) -> Compose:
    """Validate an already interpolated compose tree (also how a state file's copy is read back)."""
    if not isinstance(data, dict) or not isinstance(data.get("services"), dict) or not data["services"]:
        raise ComposeError("compose file: needs a 'services' mapping with at least one service")
    for key in data:
        if key not in _TOP_KEYS and not str(key).startswith("x-"):
            raise ComposeError(f"compose file: unknown top-level key {key!r}")
    services = {str(n): _service(str(n), spec, Path(project_dir)) for n, spec in data["services"].items()}
    for service in services.values():
        for dep in service.depends_on:
            if dep.service not in services:
                raise ComposeError(f"services.{service.name}.depends_on: no service {dep.service!r}")
            if dep.condition == "service_healthy" and services[dep.service].healthcheck is None:
                raise ComposeError(f"services.{service.name}.depends_on.{dep.service}: service_healthy, "
                                   f"but {dep.service} has no healthcheck")
    compose = Compose(name=str(data.get("name") or Path(project_dir).name), project_dir=Path(project_dir),
                      services=services, settings=_settings(data.get("x-mirrorfield") or {}),
                      data=data, missing_variables=missing)
    compose.start_order()  # raises on a dependency cycle
    return compose


def _service(name: str, spec: Any, project_dir: Path) -> Service:
    where = f"services.{name}"
    if not isinstance(spec, dict):
        raise ComposeError(f"{where}: must be a mapping")
    for key in spec:
        if key not in _LAUNCHER_KEYS and key not in _DOCKER_ONLY_KEYS and not str(key).startswith("x-"):
            raise ComposeError(f"{where}: unknown key {key!r}")
    command = _argv(spec.get("entrypoint"), f"{where}.entrypoint") + _argv(spec.get("command"), f"{where}.command")
    if not command:
        raise ComposeError(f"{where}: needs a 'command' (the launcher runs processes, not images)")
    grace = parse_duration(spec.get("stop_grace_period", "10s"), f"{where}.stop_grace_period")
    return Service(
        name=name, command=command,
        environment=tuple(_environment(spec.get("environment"), f"{where}.environment").items()),
        depends_on=_depends_on(spec.get("depends_on"), where), restart=_restart(spec.get("restart", "no"), where),
        healthcheck=parse_healthcheck(spec.get("healthcheck"), f"{where}.healthcheck"),
        profiles=tuple(_strings(spec.get("profiles", []), f"{where}.profiles")),
        working_dir=project_dir / str(spec.get("working_dir", ".")),
        stop_signal=_signal(spec.get("stop_signal", "SIGTERM"), where), stop_grace_period=grace)


def _argv(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if isinstance(value, str):
        return tuple(shlex.split(value))
    return tuple(_strings(value, where))


def _strings(value: Any, where: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, (str, int, float)) and not isinstance(v, bool)
                                              for v in value):
        raise ComposeError(f"{where}: must be a list of strings")
    return [str(v) for v in value]


def _environment(value: Any, where: str) -> dict[str, str]:
    """A mapping or a list of "K=V"; a key with no value is taken from the launcher's own environment
    at spawn time (compose semantics) and is recorded here as absent."""
    if value is None:
        return {}
    items: list[tuple[Any, Any]]
    if isinstance(value, dict):
        items = list(value.items())
    elif isinstance(value, list):
        items = [tuple(str(v).split("=", 1)) if "=" in str(v) else (str(v), None) for v in value]
    else:
        raise ComposeError(f"{where}: must be a mapping or a list of KEY=VALUE")
    out: dict[str, str] = {}
    for key, val in items:
        if val is None:
            continue
        if isinstance(val, bool):
            raise ComposeError(f"{where}.{key}: quote booleans ('true'), compose requires it")
        out[str(key)] = str(val)
    return out


def _depends_on(value: Any, where: str) -> tuple[Dependency, ...]:
    if value is None:
        return ()
    if isinstance(value, list):
        return tuple(Dependency(s) for s in _strings(value, f"{where}.depends_on"))
    if not isinstance(value, dict):
        raise ComposeError(f"{where}.depends_on: must be a list of names or a mapping")
    deps = []
    for dep, opts in value.items():
        condition = (opts or {}).get("condition", "service_started") if isinstance(opts, dict) else None
        if condition not in _CONDITIONS:
            raise ComposeError(f"{where}.depends_on.{dep}.condition: {condition!r} is not one of "
                               f"{', '.join(_CONDITIONS)}")
        required = opts.get("required", True) if isinstance(opts, dict) else True
        if not isinstance(required, bool):
            raise ComposeError(f"{where}.depends_on.{dep}.required: {required!r} is not true or false")
        deps.append(Dependency(str(dep), condition, required))
    return tuple(deps)


def _restart(value: Any, where: str) -> RestartPolicy:
    if value is False or value is None:  # YAML 1.1 reads an unquoted `no` as false
        return RestartPolicy("no")
    mode, _, count = str(value).partition(":")
    if mode not in _RESTART_MODES or (count and (mode != "on-failure" or not count.isdigit())):
        raise ComposeError(f"{where}.restart: {value!r} is not one of no, always, on-failure[:N], "
                           "unless-stopped")
    return RestartPolicy(mode, int(count) if count else None)


def _signal(value: Any, where: str) -> int:
    name = "SIG" + str(value).upper().removeprefix("SIG")
    try:
        return int(signal.Signals[name])
    except KeyError:
        raise ComposeError(f"{where}.stop_signal: {value!r} is not a signal name like SIGTERM") from None


def _settings(value: Any) -> LauncherSettings:
    if not isinstance(value, dict):
        raise ComposeError("x-mirrorfield: must be a mapping")
    for key in value:
        if key not in ("bus", "restart_backoff", "default_profiles"):
            raise ComposeError(f"x-mirrorfield: unknown key {key!r}")
    bus = _environment(value.get("bus"), "x-mirrorfield.bus")
    backoff = value.get("restart_backoff") or {}
    if not isinstance(backoff, dict) or set(backoff) - {"initial", "max", "reset_after"}:
        raise ComposeError("x-mirrorfield.restart_backoff: a mapping of initial, max, reset_after")
    defaults = {"initial": Backoff.initial, "max": Backoff.maximum, "reset_after": Backoff.reset_after}
    times = [parse_duration(backoff.get(k, d), f"x-mirrorfield.restart_backoff.{k}") for k, d in defaults.items()]
    return LauncherSettings(
        bus=tuple(bus.items()), backoff=Backoff(*times),
        default_profiles=tuple(_strings(value.get("default_profiles", []), "x-mirrorfield.default_profiles")))
