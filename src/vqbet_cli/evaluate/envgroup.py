"""A group of environments stepped together: in this process, or spread over workers.

The evaluation loop sees one interface either way: `reset(seeds)` gives the first
observations, `step(rows, actions)` steps the named rows and returns what each one saw.
Workers are forked processes, each holding every W-th environment; a step sends each
worker its rows' actions first and then collects the answers, so the workers' physics runs
in parallel.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from vqbet_cli import observations
from vqbet_cli.envs.registry import make_env
from vqbet_cli.errors import VqbetError


@dataclass
class StepResult:
    obs: np.ndarray
    reward: float
    terminated: bool
    truncated: bool
    info: dict[str, Any]  # JSON-able scalars only (see `scalar_info`)
    state: np.ndarray | None = None  # with record=True, the state before the step
    frame: np.ndarray | None = None  # with render=True, the frame after the step


def scalar_info(info: dict[str, Any]) -> dict[str, Any]:
    """The JSON-able part of an info dict: numbers, booleans, int lists (Kitchen's
    completed tasks) and lists of int lists."""
    kept: dict[str, Any] = {}
    for key, value in info.items():
        if isinstance(value, (bool, np.bool_)):
            kept[key] = bool(value)
        elif isinstance(value, (int, np.integer)):
            kept[key] = int(value)
        elif isinstance(value, (float, np.floating)):
            kept[key] = float(value)
        elif isinstance(value, (list, tuple)) and all(
            isinstance(v, (int, np.integer)) and not isinstance(v, bool) for v in value
        ):
            kept[key] = [int(v) for v in value]
        elif isinstance(value, (list, tuple)) and all(
            isinstance(v, (list, tuple)) and all(isinstance(x, (int, np.integer)) for x in v)
            for v in value
        ):
            kept[key] = [[int(x) for x in v] for v in value]
    return kept


class _Envs:
    """Environments of one process, addressed by their row in the group."""

    def __init__(self, env_name: str, rows: list[int], render_size: int | None) -> None:
        kwargs: dict[str, Any] = {}
        if render_size is not None:
            kwargs = {"render_mode": "rgb_array", "render_size": render_size}
        self.envs = {row: make_env(env_name, **kwargs) for row in rows}
        self.render = render_size is not None

    def reset(
        self, seeds: dict[int, tuple[int, dict[str, Any] | None]]
    ) -> dict[int, tuple[np.ndarray, np.ndarray | None]]:
        out = {}
        for row, (seed, options) in seeds.items():
            obs, _ = self.envs[row].reset(seed=seed, options=options)
            out[row] = (obs, self._frame(row))
        return out

    def step(self, actions: dict[int, np.ndarray], record: bool) -> dict[int, StepResult]:
        results = {}
        for row, action in actions.items():
            env = self.envs[row]
            state = env.get_state() if record and hasattr(env, "get_state") else None
            obs, reward, terminated, truncated, info = env.step(action)
            results[row] = StepResult(
                obs,
                float(reward),
                bool(terminated),
                bool(truncated),
                scalar_info(info),
                state,
                self._frame(row),
            )
        return results

    def _frame(self, row: int) -> np.ndarray | None:
        return self.envs[row].render() if self.render else None

    def close(self) -> None:
        """Close every environment and let go of it. Whatever still refers to this object
        (a stack frame kept by a stored exception, say) then holds no simulation."""
        envs, self.envs = self.envs, {}
        for env in envs.values():
            env.close()


def _serve(conn: Connection, env_name: str, rows: list[int], render_size: int | None) -> None:
    try:
        envs = _Envs(env_name, rows, render_size)
    except Exception as exc:  # reported to the parent, which raises it
        conn.send(("error", f"{type(exc).__name__}: {exc}"))
        return
    conn.send(("ok", None))
    while True:
        command, payload = conn.recv()
        if command == "close":
            envs.close()
            conn.close()
            return
        try:
            result = envs.reset(payload) if command == "reset" else envs.step(*payload)
        except Exception as exc:
            conn.send(("error", f"{type(exc).__name__}: {exc}"))
            continue
        conn.send(("ok", result))


def _answer(conn: Connection) -> Any:
    try:
        status, value = conn.recv()
    except EOFError as exc:
        raise VqbetError("an environment worker stopped unexpectedly") from exc
    if status == "error":
        raise VqbetError(f"an environment worker failed: {value}")
    return value


class EnvGroup:
    """`n` instances of one registered environment, stepped by row; with `render_size`,
    each step also returns the frame rendered at that size."""

    def __init__(
        self, env_name: str, n: int, workers: int = 1, render_size: int | None = None
    ) -> None:
        self.n = n
        self.workers = max(1, min(workers, n))
        self._local: _Envs | None = None
        self._conns: list[Connection] = []
        self._procs: list[Any] = []
        self._owner = [row % self.workers for row in range(n)]
        if self.workers == 1:
            self._local = _Envs(env_name, list(range(n)), render_size)
            return
        # Fork: the children inherit the loaded modules, so starting them costs milliseconds.
        try:
            self._start_workers(env_name, render_size)
        except BaseException:
            self.close()
            raise

    def _start_workers(self, env_name: str, render_size: int | None) -> None:
        context = multiprocessing.get_context("fork")
        for worker in range(self.workers):
            parent, child = context.Pipe()
            rows = [row for row in range(self.n) if self._owner[row] == worker]
            proc = context.Process(
                target=_serve, args=(child, env_name, rows, render_size), daemon=True
            )
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        for conn in self._conns:
            _answer(conn)

    def reset(
        self, seeds: list[int], options: list[dict[str, Any] | None] | None = None
    ) -> tuple[observations.Batch, list[np.ndarray | None]]:
        """First observations (n, O), or {part: (n, ...)} for named parts, and frames of
        every row, env row i seeded seeds[i] (and reset with options[i]: a commanded goal)."""
        options = options if options is not None else [None] * len(seeds)
        per_row = {row: (seed, options[row]) for row, seed in enumerate(seeds)}
        by_row = self._call("reset", per_row, ())
        obs = observations.stack([by_row[row][0] for row in range(self.n)])
        return obs, [by_row[row][1] for row in range(self.n)]

    def step(self, rows: list[int], actions: np.ndarray, record: bool = False) -> list[StepResult]:
        """Step each of `rows` with its action (actions[k] for rows[k])."""
        by_row = self._call("step", dict(zip(rows, actions, strict=True)), (record,))
        return [by_row[row] for row in rows]

    def _call(self, command: str, per_row: dict[int, Any], extra: tuple[Any, ...]) -> dict:
        if self._local is not None:
            method = getattr(self._local, command)
            return method(per_row, *extra)
        if not self._conns:
            raise VqbetError("the environment group is closed")
        parts: list[dict[int, Any]] = [{} for _ in self._conns]
        for row, value in per_row.items():
            parts[self._owner[row]][row] = value
        busy = [w for w, part in enumerate(parts) if part]
        for w in busy:
            self._conns[w].send((command, (parts[w], *extra) if extra else parts[w]))
        merged: dict[int, Any] = {}
        for w in busy:
            merged.update(_answer(self._conns[w]))
        return merged

    def close(self) -> None:
        """Close the environments: each batch's are released before the next is made."""
        if self._local is not None:
            local, self._local = self._local, None
            local.close()
        for conn in self._conns:
            try:
                conn.send(("close", None))
                conn.close()
            except (BrokenPipeError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=5)
            if proc.is_alive():
                proc.terminate()
        self._conns, self._procs = [], []

    def __enter__(self) -> EnvGroup:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
