"""VectorEnv: N Envs spread over worker processes (spawn + pipes); every method applies to all envs at once."""

from __future__ import annotations

import multiprocessing as mp
import traceback
from typing import Any, Callable, Sequence

from vlnrepro.config import EnvConfig
from vlnrepro.environment.agent import R2R_AGENT, AgentConfig

SceneSource = str | Callable[[], Any]  # a benchmark scene id, or a picklable zero-argument factory returning a Scene


def _make_env(source: SceneSource, agent: AgentConfig, env_cfg: EnvConfig, seed: int, cache_dir: str | None):
    """Build one Env from a scene id (vlnrepro.scenes.get_scene) or a scene factory."""
    from vlnrepro.environment.env import Env

    if isinstance(source, str):
        from vlnrepro.scenes import get_scene

        scene = get_scene(source, cache_dir)
    else:
        scene = source()
    return Env(scene, agent, env_cfg, seed)


def _worker(conn, specs: list[tuple[SceneSource, AgentConfig, EnvConfig, int, str | None]]) -> None:
    """Worker loop: build its envs, then answer ('call', [(local_index, method, args, kwargs)]) until 'close'."""
    try:
        envs = [_make_env(*spec) for spec in specs]
        conn.send(("ok", None))
    except Exception:
        conn.send(("error", traceback.format_exc()))
        return
    while True:
        cmd, payload = conn.recv()
        if cmd == "close":
            conn.close()
            return
        try:
            out = [_invoke(envs[i], name, args, kwargs) for i, name, args, kwargs in payload]
            conn.send(("ok", out))
        except Exception:
            conn.send(("error", traceback.format_exc()))


def _invoke(env: Any, name: str, args: tuple, kwargs: dict) -> Any:
    """Call a method of env, or read an attribute when it is not callable (e.g. 'state', 'path_so_far')."""
    attr = getattr(env, name)
    return attr(*args, **kwargs) if callable(attr) else attr


class VectorEnv:
    """Runs len(scenes) Envs in `num_workers` processes (env k lives in worker k % num_workers).

    num_workers=0 runs them in this process (same results, no parallelism).
    """

    def __init__(self, scenes: Sequence[SceneSource], agent: AgentConfig = R2R_AGENT, env_cfg: EnvConfig = EnvConfig(),
                 seeds: Sequence[int] | None = None, num_workers: int = 2, cache_dir: str | None = None,
                 start_method: str = "spawn"):
        self.num_envs = len(scenes)
        seeds = list(range(self.num_envs)) if seeds is None else list(seeds)
        if len(seeds) != self.num_envs:
            raise ValueError(f"VectorEnv: {len(seeds)} seeds for {self.num_envs} scenes")
        specs = [(s, agent, env_cfg, seed, cache_dir) for s, seed in zip(scenes, seeds)]
        self.num_workers = min(num_workers, self.num_envs)
        self._local = None
        self._conns, self._procs = [], []
        if self.num_workers <= 0:
            self._local = [_make_env(*spec) for spec in specs]
            return
        ctx = mp.get_context(start_method)
        for w in range(self.num_workers):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker, args=(child, specs[w::self.num_workers]), daemon=True)
            proc.start()
            child.close()
            self._conns.append(parent)
            self._procs.append(proc)
        for conn in self._conns:
            self._receive(conn)

    @staticmethod
    def _receive(conn) -> Any:
        """Result of a worker, re-raising its error here."""
        status, value = conn.recv()
        if status != "ok":
            raise RuntimeError(f"VectorEnv worker failed:\n{value}")
        return value

    def call(self, name: str, args_per_env: Sequence[tuple] | None = None, kwargs: dict | None = None) -> list[Any]:
        """Call Env.<name>(*args_per_env[k], **kwargs) on every env k (attributes are read); results in env order."""
        args = [()] * self.num_envs if args_per_env is None else [tuple(a) for a in args_per_env]
        if len(args) != self.num_envs:
            raise ValueError(f"VectorEnv.{name}: {len(args)} argument tuples for {self.num_envs} envs")
        kw = kwargs or {}
        if self._local is not None:
            return [_invoke(env, name, a, kw) for env, a in zip(self._local, args)]
        if not self._conns:
            raise RuntimeError("VectorEnv is closed")
        for w, conn in enumerate(self._conns):
            ks = range(w, self.num_envs, self.num_workers)
            conn.send(("call", [(i, name, args[k], kw) for i, k in enumerate(ks)]))
        out: list[Any] = [None] * self.num_envs
        for w, conn in enumerate(self._conns):
            for k, value in zip(range(w, self.num_envs, self.num_workers), self._receive(conn)):
                out[k] = value
        return out

    def reset(self, episodes: Sequence[Any], render: bool = True) -> list[dict[str, Any]]:
        """Env.reset on every env with its episode."""
        return self.call("reset", [(e,) for e in episodes], {"render": render})

    def step(self, actions: Sequence[Any], render: bool = True) -> list[dict[str, Any]]:
        """Env.step on every env with its action."""
        return self.call("step", [(a,) for a in actions], {"render": render})

    def execute_waypoint(self, angles: Sequence[float], distances: Sequence[float]) -> list[dict[str, Any]]:
        """Env.execute_waypoint on every env."""
        return self.call("execute_waypoint", list(zip(angles, distances)))

    def observe(self) -> list[dict[str, Any]]:
        """Env.observe on every env."""
        return self.call("observe")

    def teleport(self, positions: Sequence[Any], headings: Sequence[float]) -> list[None]:
        """Env.teleport on every env."""
        return self.call("teleport", list(zip(positions, headings)))

    def states(self) -> list[Any]:
        """Env.state of every env."""
        return self.call("state")

    def close(self) -> None:
        """Stop the workers."""
        for conn in self._conns:
            try:
                conn.send(("close", None))
            except (BrokenPipeError, OSError):
                pass
        for proc in self._procs:
            proc.join(timeout=10)
            if proc.is_alive():
                proc.terminate()
        self._conns, self._procs = [], []

    def __enter__(self) -> "VectorEnv":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
