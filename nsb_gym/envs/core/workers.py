"""Worker processes: ``gym.make_vec(id, num_envs=B, num_workers=k)`` splits the batch over k
processes, each running a native batched env of its share (physics, expert, observations and
metrics), the way EnvPool and Gymnasium's ``AsyncVectorEnv`` do it.

:class:`WorkerVectorEnv` has the API of :class:`~nsb_gym.envs.core.vector.NSBVectorEnv`
(``reset``, ``step``, ``reset_done``, ``expert_action``, ``positions``, ``headings``,
``velocities``, ``alive``, ``sim_time``, ``render`` of ``render_env``, autoreset modes, copies by
replay) and returns what ``num_workers=1`` returns, env for env, bit for bit: worker j holds the
envs ``[o_j, o_j + B_j)`` of the batch (the first ``B % k`` workers one more), and env i is seeded
``s + i`` whatever worker holds it.

* **Data.** Actions, observations, rewards, flags, the typed state and every ``info`` entry pass
  through one block of shared memory (:mod:`multiprocessing.shared_memory`), laid out once from a
  probe env (B = 1) built in the parent; each worker reads and writes its rows. A pipe per worker
  carries only one-byte commands and their replies on the hot path (``step``, ``expert_action``):
  nothing is pickled there. Resets pickle the envs' generator states (the parent keeps them, for
  copies and pickles by replay). After an ``expert_action(m)``, the workers compute the expert of
  m at each new state in the same exchange as the step (the expert is deterministic: the same
  numbers, one round trip less), until a step finds the prefetched expert unread.
* **Wrappers in the workers.** :class:`~nsb_gym.wrappers.residual.ResidualNSBVector` over a
  worker env installs itself in every worker (:meth:`WorkerVectorEnv.add_worker_wrapper`): the
  residual's projection needs each env's tasks, which live there. The worker env then takes the
  residuals and returns the wrapped observations and infos.
* **Failures.** An exception in a worker is raised in the parent, with the worker's traceback as
  its cause; a worker that dies (killed, crashed) raises :class:`WorkerDied` within a second and
  closes the env. After a failed ``step`` or ``reset`` the env must be reset.
* **Shutdown.** :meth:`WorkerVectorEnv.close`, garbage collection (a finalizer) and the end of the
  interpreter stop the workers (a second later they are terminated) and free the shared memory.
  Workers ignore Ctrl-C (SIGINT): a ``KeyboardInterrupt`` in the parent during an exchange closes
  the env and is raised again. A worker whose parent is gone exits (its pipe closes).
* **Processes.** Started with the ``forkserver`` method where the platform has it (else
  ``spawn``; never a plain ``fork`` of a process that may run torch threads), with the package
  preloaded in the server, so a worker starts in a fraction of a second after the first.

The default is ``num_workers=1`` (no process is started); at small B one process is faster
(``benchmarks/bench_vector.py`` prints where the cross-over lies).
"""

from __future__ import annotations

import atexit
import dataclasses
import multiprocessing as mp
import pickle
import signal
import sys
import traceback
import weakref
from multiprocessing import shared_memory

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .replay import ReplayCopy

__all__ = ["WorkerVectorEnv", "WorkerDied", "split_envs"]

#: seconds a worker has to stop after "close" before it is terminated
_JOIN_TIMEOUT = 1.0
#: seconds between two checks that a worker the parent waits for is alive
_POLL = 0.25
_FINAL_KEYS = ("final_obs", "_final_obs", "final_info", "_final_info")


def split_envs(num_envs: int, num_workers: int) -> list[tuple[int, int]]:
    """The ``[lo, hi)`` env rows of each worker: consecutive, the first ``B % k`` one longer."""
    q, r = divmod(int(num_envs), int(num_workers))
    out, lo = [], 0
    for j in range(int(num_workers)):
        hi = lo + q + (j < r)
        out.append((lo, hi))
        lo = hi
    return out


class WorkerDied(RuntimeError):
    """A worker process died (killed, crashed) while the parent waited for it."""


class _RemoteTraceback(Exception):
    """The traceback of an exception raised in a worker (the ``__cause__`` of the one raised)."""

    def __init__(self, tb: str):
        super().__init__(tb)
        self.tb = tb

    def __str__(self):
        return self.tb


# ---------------------------------------------------------------------- the shared block
def _flatten(d: dict, prefix: tuple = ()) -> dict:
    """``{path: array}`` of a (nested) info dict, the final_* entries left out."""
    out = {}
    for k, v in d.items():
        if not prefix and k in _FINAL_KEYS:
            continue
        if isinstance(v, dict):
            out.update(_flatten(v, prefix + (k,)))
        else:
            out[prefix + (k,)] = np.asarray(v)
    return out


def _unflatten(flat: dict) -> dict:
    out: dict = {}
    for path, v in flat.items():
        d = out
        for k in path[:-1]:
            d = d.setdefault(k, {})
        d[path[-1]] = v
    return out


@dataclasses.dataclass(frozen=True)
class _Layout:
    """Where each (B, ...) array lies in the shared block: name -> (offset, dtype, per-env shape)."""

    num_envs: int
    fields: dict
    size: int

    @classmethod
    def of(cls, num_envs: int, entries: dict) -> _Layout:
        fields, off = {}, 0
        for name, (dtype, shape) in entries.items():
            dtype = np.dtype(dtype)
            fields[name] = (off, dtype.str, tuple(shape))
            nbytes = int(num_envs * np.prod(shape, dtype=np.int64) * dtype.itemsize)
            off += -(-nbytes // 64) * 64  # 64-byte aligned
        return cls(int(num_envs), fields, max(off, 64))

    def arrays(self, buf) -> dict:
        return {name: np.ndarray((self.num_envs,) + shape, np.dtype(dt), buffer=buf, offset=off)
                for name, (off, dt, shape) in self.fields.items()}


def _entries(probe, obs_dim: int, info: dict, same_step: bool) -> dict:
    """The shared arrays of a worker env like ``probe`` (B = 1): name -> (dtype, per-env shape)."""
    base = probe.unwrapped
    n, a = base.n_robots, base.n_robots * base.action_dim
    entries = {
        "act": (np.float64, (a,)), "obs": (np.float32, (obs_dim,)), "rew": (np.float64, ()),
        "term": (np.bool_, ()), "trunc": (np.bool_, ()), "expert": (np.float32, (a,)),
        "pos": (np.float64, (n, 2)), "head": (np.float64, (n,)), "vel": (np.float64, (n, 2)),
        "alive": (np.bool_, (n,)), "time": (np.float64, ()),
    }
    for path, v in _flatten(info).items():
        if v.ndim < 1 or v.shape[0] != 1 or v.dtype.kind not in "biuf":
            raise TypeError(f"info[{'/'.join(path)}]: expected a numeric array with a leading "
                            f"env axis, got {v.dtype} {v.shape}")
        entries[("info",) + path] = (v.dtype, v.shape[1:])
        if same_step:
            entries[("final",) + path] = (v.dtype, v.shape[1:])
    if same_step:
        entries["final_obs"] = (np.float32, (obs_dim,))
    return entries


# ---------------------------------------------------------------------- the worker process
def _attach(name: str) -> shared_memory.SharedMemory:
    """Attach to the parent's block. The workers share the parent's resource tracker (forkserver
    and spawn pass it on), so an attachment before Python 3.13 re-registers a name the tracker
    already holds, and the parent's ``unlink`` unregisters it once for all."""
    if sys.version_info >= (3, 13):
        return shared_memory.SharedMemory(name=name, track=False)
    return shared_memory.SharedMemory(name=name)


class _Worker:
    """The worker side: its env (wrappers included), its rows of the shared block."""

    def __init__(self, vector_cls, num_envs, kwargs, wrappers, lo, hi):
        self.lo, self.hi = lo, hi
        env = vector_cls(num_envs=num_envs, first_env=lo, **kwargs)
        for cls, kw in wrappers:
            env = cls(env, **kw)
        self.env = env
        self.shm = None
        self.arr: dict = {}

    def layout(self, name, layout):
        self.arr = {}
        if self.shm is not None:
            self.shm.close()
        self.shm = _attach(name)
        rows = slice(self.lo, self.hi)
        self.arr = {k: v[rows] for k, v in layout.arrays(self.shm.buf).items()}

    def _state(self):
        base, arr = self.env.unwrapped, self.arr
        arr["pos"][...] = base.positions
        arr["head"][...] = base.headings
        arr["vel"][...] = base.velocities
        arr["alive"][...] = base.alive
        arr["time"][...] = base.sim_time

    def _write(self, obs, info, final=False):
        arr = self.arr
        arr["final_obs" if final else "obs"][...] = obs
        prefix = "final" if final else "info"
        for path, v in _flatten(info).items():
            arr[(prefix,) + path][...] = v

    def _outputs(self, obs, info):
        self._write(obs, info)
        if "final_obs" in self.arr:  # SAME_STEP: the last obs and infos of the envs that ended
            if "final_info" in info:
                self._write(info["final_obs"], info["final_info"], final=True)
            else:  # none ended here: the final rows are this step's, their masks False
                fin = {k: (np.zeros_like(v) if k[-1].startswith("_") else v)
                       for k, v in _flatten(info).items()}
                self._write(obs, _unflatten(fin), final=True)
        self._state()

    def reset(self, states, options):
        base = self.env.unwrapped
        base.sim.rngs = [ReplayCopy._generator(st) for st in states]
        base._started = True  # reset(seed=None) keeps the generators set above
        obs, info = self.env.reset(options=options)
        self._outputs(obs, info)

    def step(self):
        obs, rew, term, trunc, info = self.env.step(self.arr["act"].copy())
        arr = self.arr
        arr["rew"][...] = rew
        arr["term"][...] = term
        arr["trunc"][...] = trunc
        self._outputs(obs, info)

    def reset_done(self):
        obs, info = self.env.unwrapped.reset_done()
        self._outputs(obs, info)

    def expert(self, method):
        self.arr["expert"][...] = self.env.unwrapped.expert_action(method)

    def generators(self):
        return [g.bit_generator.state for g in self.env.unwrapped.sim.rngs]

    def render(self, b):
        base = self.env.unwrapped
        base.render_env = b
        return base.render()

    def add_wrapper(self, cls, kwargs):
        self.env = cls(self.env, **kwargs)

    def close(self):
        self.arr = {}
        try:
            self.env.close()
        finally:
            if self.shm is not None:
                self.shm.close()


def _send_error(conn, exc):
    tb = traceback.format_exc()
    try:
        payload = pickle.dumps((exc, tb))
    except Exception:  # noqa: BLE001 - an exception that does not pickle: its text
        payload = pickle.dumps((RuntimeError(repr(exc)), tb))
    try:
        conn.send_bytes(b"X" + payload)
    except OSError:
        pass


def _worker_main(conn, vector_cls, num_envs, kwargs, wrappers, lo, hi):
    """A worker's loop: build its env, then serve the parent's commands until "close"."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    try:
        w = _Worker(vector_cls, num_envs, kwargs, wrappers, lo, hi)
    except BaseException as exc:  # noqa: BLE001 - reported to the parent
        _send_error(conn, exc)
        return
    conn.send_bytes(b"K")
    while True:
        try:
            msg = conn.recv_bytes()
        except (EOFError, OSError):  # the parent is gone
            break
        op = msg[:1]
        try:
            reply = b"K"
            if op == b"S":  # step, then the expert of the method named (if any: a prefetch)
                w.step()
                if len(msg) > 1:
                    w.expert(msg[1:].decode())
            elif op == b"E":
                w.expert(msg[1:].decode())
            elif op == b"R":
                states, options, prefetch = pickle.loads(msg[1:])
                w.reset(states, options)
                if prefetch:
                    w.expert(prefetch)
            elif op == b"D":
                w.reset_done()
                if len(msg) > 1:
                    w.expert(msg[1:].decode())
            elif op == b"G":
                reply = b"P" + pickle.dumps(w.generators())
            elif op == b"V":
                reply = b"P" + pickle.dumps(w.render(int(msg[1:])))
            elif op == b"L":
                w.layout(*pickle.loads(msg[1:]))
            elif op == b"W":
                w.add_wrapper(*pickle.loads(msg[1:]))
            elif op == b"C":
                w.close()
                conn.send_bytes(b"K")
                break
            else:
                raise RuntimeError(f"unknown command {op!r}")
            conn.send_bytes(reply)
        except BaseException as exc:  # noqa: BLE001 - reported to the parent
            _send_error(conn, exc)
    conn.close()


def _shutdown(procs, conns, shm) -> None:
    """Stop the workers (close, then terminate a second later) and free the shared block."""
    for conn, p in zip(conns, procs, strict=True):
        if p.is_alive():
            try:
                conn.send_bytes(b"C")
            except OSError:
                pass
    for p in procs:
        p.join(_JOIN_TIMEOUT)
        if p.is_alive():
            p.terminate()
            p.join(_JOIN_TIMEOUT)
    for conn in conns:
        conn.close()
    for block in shm:
        try:
            block.close()
        except BufferError:  # arrays of the parent still point at it (interpreter exit)
            pass
        try:
            block.unlink()
        except FileNotFoundError:
            pass
    shm.clear()


def _context(name):
    if name is None:
        name = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
    ctx = mp.get_context(name)
    if name == "forkserver":
        ctx.set_forkserver_preload([__name__])
    return ctx


# ---------------------------------------------------------------------- the parent side
class WorkerVectorEnv(ReplayCopy, VectorEnv):
    """The native batched env of a mission split over worker processes (module docstring).

    Built by ``VectorEnv(num_envs=B, num_workers=k, ...)`` (``gym.make_vec``'s entry point) when
    ``k > 1``.

    Args:
        vector_cls: the mission's native batched class (``<mission>_v0.VectorEnv``).
        num_envs: B.
        num_workers: k, 1 <= k <= B.
        render_mode: None, "rgb_array" or "human" (env ``render_env`` is drawn; the workers draw
            "rgb_array" frames, which "human" shows in a window of the parent).
        autoreset_mode: as the native env.
        shard_size: each worker's physics shard size (as the native env).
        mp_context: the multiprocessing start method (default "forkserver" where available,
            else "spawn").
        wrappers: ``[(wrapper_cls, kwargs)]`` already installed in the workers (copies).
        **kwargs: the mission config.
    """

    def __init__(self, vector_cls, num_envs: int = 1, num_workers: int = 2, render_mode=None,
                 autoreset_mode=AutoresetMode.NEXT_STEP, shard_size=None, mp_context=None,
                 wrappers=(), **kwargs):
        from .vector import RENDER_MODES

        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or \
                num_envs < 1:
            raise ValueError(f"num_envs: expected an integer >= 1, got {num_envs!r}")
        if isinstance(num_workers, bool) or not isinstance(num_workers, (int, np.integer)) or \
                not 1 <= num_workers <= num_envs:
            raise ValueError(f"num_workers: expected an integer in [1, num_envs = {num_envs}], "
                             f"got {num_workers!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode: expected one of {RENDER_MODES} or None, got "
                             f"{render_mode!r}")
        if mp_context is not None and mp_context not in mp.get_all_start_methods():
            raise ValueError(f"mp_context: expected one of {mp.get_all_start_methods()} or None, "
                             f"got {mp_context!r}")
        self.vector_cls = vector_cls
        self.num_envs, self.num_workers = int(num_envs), int(num_workers)
        self.render_mode, self.render_env = render_mode, 0
        self.shard_size, self.mp_context = shard_size, mp_context
        self._wrappers = list(wrappers)
        self._inner_kwargs = dict(kwargs, render_mode=None if render_mode is None else "rgb_array",
                                  autoreset_mode=autoreset_mode, shard_size=shard_size)
        self._procs: list = []
        self._conns: list = []
        self._shm: list = []
        self._arr: dict = {}
        self._finalizer = None
        self._window = None
        self._autoreset = np.zeros(int(num_envs), dtype=bool)  # NEXT_STEP: pending resets
        # the expert prefetch: after an expert_action(m), the workers compute the expert of m at
        # every new state (in the same exchange as the step), until a step finds it unused
        self._prefetch: str | None = None  # the method the workers compute after each step
        self._ready: str | None = None  # the method whose expert the shared rows hold now
        self._asked = False  # whether expert_action read the prefetched rows since the step
        self._started = False  # ready to step (a reset succeeded since the last failure)
        self._seeded = False  # reset at least once (reset(seed=None) then keeps the generators)
        self._probe()  # spaces, config and the shared layout (bad kwargs raise here, cleanly)
        ctx = _context(mp_context)
        self._ctx_name = ctx.get_start_method()
        self._start(ctx)

    # ------------------------------------------------------------------ building
    def _probe(self):
        """Build one env (B = 1) here with the workers' wrappers: spaces, config, info entries."""
        probe = self.vector_cls(num_envs=1, **dict(self._inner_kwargs, render_mode=None))
        for cls, kw in self._wrappers:
            probe = cls(probe, **kw)
        try:
            base = probe.unwrapped
            self.config, self.scenario_cls = base.config, base.scenario_cls
            self.n_robots, self.n_slots = base.n_robots, base.n_slots
            self.obs_dim, self.action_dim = base.obs_dim, base.action_dim
            self.obs_low, self.obs_high = base.obs_low, base.obs_high
            self.autoreset_mode = base.autoreset_mode
            self.metadata = dict(base.metadata)
            self._obs_slices = base.obs_slices
            self.single_action_space = probe.single_action_space
            self.single_observation_space = probe.single_observation_space
            self.action_space = batch_space(self.single_action_space, self.num_envs)
            self.observation_space = batch_space(self.single_observation_space, self.num_envs)
            obs, info = probe.reset(seed=0)
            step_info = probe.step(np.zeros((1,) + self.single_action_space.shape))[4]
            # the entries of a reset's and of a step's info (a wrapper may add some to steps)
            self._keys = {"reset": set(_flatten(info)), "step": set(_flatten(step_info))}
            same = self.autoreset_mode == AutoresetMode.SAME_STEP
            self._layout = _Layout.of(self.num_envs,
                                      _entries(probe, obs.shape[1], {**info, **step_info}, same))
        finally:
            probe.close()

    def _allocate(self):
        """A new shared block for the current layout (the old one, if any, is freed)."""
        shm = shared_memory.SharedMemory(create=True, size=self._layout.size)
        old = list(self._shm)
        self._shm[:] = [shm]
        self._arr = self._layout.arrays(shm.buf)
        for block in old:
            block.close()
            block.unlink()
        return shm

    def _start(self, ctx):
        shm = self._allocate()
        self._rows = split_envs(self.num_envs, self.num_workers)
        for lo, hi in self._rows:
            parent, child = ctx.Pipe()
            p = ctx.Process(target=_worker_main, daemon=True, name=f"nsb_gym worker {lo}-{hi}",
                            args=(child, self.vector_cls, hi - lo, self._inner_kwargs,
                                  self._wrappers, lo, hi))
            p.start()
            child.close()
            self._procs.append(p)
            self._conns.append(parent)
        self._finalizer = weakref.finalize(self, _shutdown, self._procs, self._conns, self._shm)
        self._exchange([None] * self.num_workers)  # each worker built its env
        self._broadcast(b"L" + pickle.dumps((shm.name, self._layout)))

    def add_worker_wrapper(self, wrapper_cls, kwargs: dict) -> None:
        """Wrap every worker's env in ``wrapper_cls(env, **kwargs)`` (a Gymnasium vector
        wrapper, e.g. :class:`~nsb_gym.wrappers.residual.ResidualNSBVector`).

        This env then takes the wrapper's actions and returns its observations and infos, and
        must be reset; copies and pickles rebuild it with its wrappers.
        """
        self._wrappers.append((wrapper_cls, dict(kwargs)))
        self._ready = self._prefetch = None
        self._probe()
        self._broadcast(b"W" + pickle.dumps((wrapper_cls, dict(kwargs))))
        shm = self._allocate()
        self._broadcast(b"L" + pickle.dumps((shm.name, self._layout)))
        self._started = False

    # ------------------------------------------------------------------ the protocol
    def _recv(self, j) -> bytes:
        """Worker j's reply; a worker that died raises :class:`WorkerDied`."""
        conn, p = self._conns[j], self._procs[j]
        while not conn.poll(_POLL):
            if not p.is_alive():
                raise WorkerDied(f"worker {j} (envs {self._rows[j][0]}-{self._rows[j][1] - 1}) "
                                 f"died with exit code {p.exitcode}; the env is closed")
        try:
            return conn.recv_bytes()
        except (EOFError, OSError):
            raise WorkerDied(f"worker {j} closed its pipe (exit code {p.exitcode}); the env is "
                             f"closed. If its traceback above says the process started before "
                             f"the current one finished bootstrapping, guard the script's code "
                             f"with `if __name__ == '__main__':` (the {self._ctx_name} start "
                             f"method imports the main module in every worker)") from None

    @staticmethod
    def _raise_errors(replies) -> None:
        """Raise the first worker exception among ``replies``, its traceback as the cause."""
        for j, msg in enumerate(replies):
            if msg is not None and msg[:1] == b"X":
                exc, tb = pickle.loads(msg[1:])
                raise exc from _RemoteTraceback(f"\n\nworker {j}'s traceback:\n{tb}")

    def _exchange(self, msgs) -> list:
        """Send ``msgs[j]`` to worker j (None: send nothing, just wait), collect every reply.

        A worker's exception is raised after every reply was collected (the pipes stay in step);
        a dead worker or Ctrl-C closes the env.
        """
        if not self._procs:
            raise RuntimeError("the env is closed (its worker processes were stopped)")
        try:
            for conn, msg in zip(self._conns, msgs, strict=True):
                if msg is not None:
                    conn.send_bytes(msg)
            replies = [self._recv(j) for j in range(self.num_workers)]
        except BaseException:
            self.close()
            raise
        self._raise_errors(replies)
        return replies

    def _broadcast(self, msg) -> list:
        return self._exchange([msg] * self.num_workers)

    # ------------------------------------------------------------------ typed state
    @property
    def positions(self) -> np.ndarray:
        """(B, n, 2) true positions m of the agents (lost robots' slots: their last position)."""
        return self._arr["pos"].copy()

    @property
    def headings(self) -> np.ndarray:
        """(B, n) true headings rad of the agents."""
        return self._arr["head"].copy()

    @property
    def velocities(self) -> np.ndarray:
        """(B, n, 2) true velocities m/s of the agents."""
        return self._arr["vel"].copy()

    @property
    def alive(self) -> np.ndarray:
        """(B, n) bool, agents in the arena."""
        return self._arr["alive"].copy()

    @property
    def sim_time(self) -> np.ndarray:
        """(B,) simulated time of each env, s."""
        return self._arr["time"].copy()

    @property
    def dt(self) -> float:
        """Control period, s."""
        return self.config.dt

    @property
    def obs_slices(self) -> dict:
        """Named slices of one agent's observation (the native env's)."""
        return dict(self._obs_slices)

    # ------------------------------------------------------------------ API
    def _info_of(self, prefix, call):
        """The info of the last ``call`` ("reset" or "step") from the rows of ``prefix``
        ("info", or "final": the final infos of SAME_STEP)."""
        keys = self._keys[call]
        return _unflatten({path[1:]: v.copy() for path, v in self._arr.items()
                           if isinstance(path, tuple) and path[0] == prefix and path[1:] in keys})

    def reset(self, *, seed=None, options=None):
        """Reset every environment; env i seeded with ``seed + i`` (as the native env)."""
        from .fields import check_reset_options
        from .vector import seeds_of

        check_reset_options(options)
        seeds = seeds_of(seed, self.num_envs)
        old = [None] * self.num_envs
        if self._seeded and any(s is None for s in seeds):  # those envs keep their generators
            old = [self._generator(st) for rep in self._broadcast(b"G")
                   for st in pickle.loads(rep[1:])]
        rngs = [seeding.np_random(s)[0] if (s is not None or not self._seeded) else r
                for s, r in zip(seeds, old, strict=True)]
        self._reset_with(rngs, options)
        return self._arr["obs"].copy(), self._info_of("info", "reset")

    def _next_prefetch(self) -> bytes:
        """The method to prefetch with the next state (stopped once a prefetch went unused)."""
        if self._prefetch is not None and self._ready == self._prefetch and not self._asked:
            self._prefetch = None
        self._ready, self._asked = None, False
        return b"" if self._prefetch is None else self._prefetch.encode()

    def _reset_with(self, rngs, options):
        self._record_reset(rngs, options)
        self._started = False
        states = [g.bit_generator.state for g in rngs]
        pre = self._next_prefetch().decode() or None
        self._exchange([b"R" + pickle.dumps((states[lo:hi], options, pre))
                        for lo, hi in self._rows])
        self._ready = pre
        self._started = self._seeded = True
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        if self.render_mode == "human":
            self.render()

    def reset_done(self):
        """Reset now the envs whose episode ended on the last ``step`` (as the native env)."""
        if not self._started:
            raise RuntimeError("reset_done() called before reset()")
        if self.autoreset_mode != AutoresetMode.NEXT_STEP:
            raise RuntimeError("reset_done(): only with AutoresetMode.NEXT_STEP (SAME_STEP resets "
                               "ended envs within step())")
        if self._wrappers:
            raise RuntimeError("reset_done(): not with wrappers in the workers")
        if self._record is not None:
            self._record["actions"].append(None)  # replayed as reset_done()
        pre = self._next_prefetch()
        self._broadcast(b"D" + pre)
        self._ready = pre.decode() or None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)
        return self._arr["obs"].copy(), self._info_of("info", "reset")

    def step(self, actions):
        """Step every environment (as the native env; the actions are validated here)."""
        from .vector import check_actions

        if not self._started:
            raise RuntimeError("step() called before reset()")
        a = check_actions(actions, self.num_envs, self.n_robots, self.action_dim)
        arr = self._arr
        arr["act"][...] = a.reshape(self.num_envs, -1)
        pre = self._next_prefetch()
        try:
            self._broadcast(b"S" + pre)
        except BaseException:
            self._started = False
            raise
        self._ready = pre.decode() or None
        self._record_step(a)
        obs, info = arr["obs"].copy(), self._info_of("info", "step")
        rew, term, trunc = arr["rew"].copy(), arr["term"].copy(), arr["trunc"].copy()
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:  # the envs the next step resets
            self._autoreset = term | trunc
        if "final_obs" in arr:
            done = term | trunc
            if done.any():
                info["final_obs"] = arr["final_obs"].copy()
                info["_final_obs"] = done.copy()
                info["final_info"] = self._info_of("final", "step")
                info["_final_info"] = done.copy()
        if self.render_mode == "human":
            self.render()
        return obs, rew, term, trunc, info

    def expert_action(self, method: str = "nsb") -> np.ndarray:
        """Expert actions (B, d n) float32 of ``method`` ("nsb", "layered", "motor_schema")."""
        from ...controllers import METHODS

        if method not in METHODS:
            raise ValueError(f"method: unknown expert method {method!r}; expected one of {METHODS}")
        if not self._started:
            raise RuntimeError("expert_action() called before reset()")
        if self._ready != method:
            self._broadcast(b"E" + method.encode())
            self._ready = self._prefetch = method
        self._asked = True
        return self._arr["expert"].copy()

    def render(self):
        """Render env ``render_env``: an (H, W, 3) uint8 frame ("rgb_array") or a window."""
        if self.render_mode is None:
            return None
        if not self._started:
            raise RuntimeError("render() called before reset()")
        b = int(self.render_env)
        if not 0 <= b < self.num_envs:
            raise ValueError(f"render_env: expected an env index in [0, {self.num_envs}), got {b}")
        j = next(j for j, (lo, hi) in enumerate(self._rows) if lo <= b < hi)
        try:
            self._conns[j].send_bytes(b"V" + str(b - self._rows[j][0]).encode())
            reply = self._recv(j)
        except BaseException:
            self.close()
            raise
        self._raise_errors([reply])
        frame = pickle.loads(reply[1:])
        if self.render_mode == "human":
            from .render import FrameWindow

            if self._window is None:
                self._window = FrameWindow(fps=self.metadata.get("render_fps", 10))
            self._window.show(frame)
            return None
        return frame

    def close_extras(self, **kwargs):
        """Stop the worker processes and free the shared memory (idempotent)."""
        if self._window is not None:
            self._window.close()
            self._window = None
        self._arr = {}
        if self._finalizer is not None:
            self._finalizer()
        self._procs, self._conns = [], []
        self._started = False

    # ------------------------------------------------------------------ copies
    def _init_kwargs(self) -> dict:
        return dict(dataclasses.asdict(self.config), vector_cls=self.vector_cls,
                    num_envs=self.num_envs, num_workers=self.num_workers,
                    render_mode=self.render_mode, autoreset_mode=self.autoreset_mode,
                    shard_size=self.shard_size, mp_context=self.mp_context,
                    wrappers=list(self._wrappers))

    def _replay(self, record) -> None:
        self._reset_with([self._generator(st) for st in record["rng"]], record["options"])
        for a in record["actions"]:
            if a is None:
                self.reset_done()
            else:
                self.step(a)


@atexit.register
def _stop_all_at_exit():  # pragma: no cover - runs at interpreter exit
    """weakref.finalize runs the finalizers of live envs at exit too; nothing else to do."""
