"""Native MuJoCo (the C engine) stepping a batch of environments from JAX, as a pure function.

`BatchStepper(model, varied_fields)` owns a persistent `mujoco.rollout` thread pool (one
thread per core) and a cache of `MjModel` copies, one per distinct set of per-env model
values. `jax_step` / `jax_forward` reach it through `jax.pure_callback(...,
vmap_method="broadcast_all")`: under `jax.vmap` the host function receives the whole batch
at once, so one call steps every env of a `lax.scan` iteration in C threads. The physics
state travels in and out as data (float64 split into two float32 halves, so nothing is
lost between calls), which keeps the step a pure function of its inputs: the same inputs
give the same outputs, whatever ran before on which thread.

Generic: nothing here knows the valve task (envs/valve/physics.py does) or NetAIF.
"""

from __future__ import annotations

import copy
import os
import threading
from collections import OrderedDict
from typing import Dict, Sequence, Tuple

import numpy as np

# The state rollout takes and returns (time, qpos, qvel, act, history, plugin, plastic),
# and the inputs held for the whole call (ctrl, mocap pose).
_CONTROL_SPEC_NAMES = ("mjSTATE_CTRL", "mjSTATE_MOCAP_POS", "mjSTATE_MOCAP_QUAT")
MAX_CACHED_MODELS = 32768  # ~34 KB each for the valve scene: ~1.1 GB at most


def split64(x: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """float64 -> (hi, lo) float32 with hi + lo == x to ~1e-14 relative (JAX runs float32)."""
    with np.errstate(over="ignore", invalid="ignore"):  # a blown-up env: the env freezes it
        hi = x.astype(np.float32)
        return hi, (x - hi).astype(np.float32)


def join64(hi: np.ndarray, lo: np.ndarray) -> np.ndarray:
    return hi.astype(np.float64) + lo.astype(np.float64)


class BatchStepper:
    """Steps [B] copies of one MjModel, each with its own values of `varied_fields`.

    model: the base mujoco.MjModel (every env shares its sizes). varied_fields: names of
    MjModel array fields that may differ per env (domain randomization); every call passes
    their per-env values, [B, *field.shape].
    """

    def __init__(self, model, varied_fields: Sequence[str], nthread: int | None = None):
        import mujoco
        import mujoco.rollout
        self._mujoco = mujoco
        self.model = model
        self.varied_fields = tuple(varied_fields)
        for name in self.varied_fields:
            if not isinstance(getattr(model, name, None), np.ndarray):
                raise ValueError(f"varied field {name!r} is not an array field of MjModel")
        self.field_shapes = {name: getattr(model, name).shape for name in self.varied_fields}
        self.state_spec = int(mujoco.mjtState.mjSTATE_FULLPHYSICS)
        self.control_spec = int(sum(int(getattr(mujoco.mjtState, n)) for n in _CONTROL_SPEC_NAMES))
        self.nstate = mujoco.mj_stateSize(model, self.state_spec)
        self.ncontrol = mujoco.mj_stateSize(model, self.control_spec)
        self.nthread = nthread or int(os.environ.get("NETAIF_NATIVE_THREADS", 0)) or max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity")
                                      else (os.cpu_count() or 1))
        self._pool = None
        self._datas = None
        self._lock = threading.Lock()
        self._models: "OrderedDict[bytes, object]" = OrderedDict()
        self._last_batch: Dict[int, Tuple[dict, list]] = {}  # B -> (field values, models)
        self.calls = 0  # host calls so far (rollout's), for benchmarks and tests

    # ----- layout ------------------------------------------------------------------------
    def state_slices(self) -> Dict[str, slice]:
        """Where time, qpos, qvel and act sit in a FULLPHYSICS state vector."""
        m = self.model
        out, start = {}, 0
        for name, size in (("time", 1), ("qpos", m.nq), ("qvel", m.nv), ("act", m.na)):
            out[name] = slice(start, start + size)
            start += size
        return out

    # ----- host side ---------------------------------------------------------------------
    def _ensure_pool(self):
        if self._pool is None:
            mj = self._mujoco
            self._pool = mj.rollout.Rollout(nthread=self.nthread)
            self._datas = [mj.MjData(self.model) for _ in range(max(1, self.nthread))]

    def _model_for(self, key: bytes, values: Dict[str, np.ndarray]):
        model = self._models.get(key)
        if model is not None:
            self._models.move_to_end(key)
            return model
        model = copy.copy(self.model)
        for name, value in values.items():
            getattr(model, name)[...] = value
        self._models[key] = model
        if len(self._models) > MAX_CACHED_MODELS:
            self._models.popitem(last=False)
        return model

    def models(self, fields: Dict[str, np.ndarray]) -> list:
        """One MjModel per env [B] for the per-env field values (cached: models are rebuilt
        only for value sets not seen before, and the list is reused while the batch repeats,
        which inside a rollout is every call: comparing costs ~1 ms at 3,072 envs)."""
        batch = next(iter(fields.values())).shape[0] if fields else 1
        last = self._last_batch.get(batch)
        if last is not None and all(np.array_equal(last[0][name], fields[name]) for name in self.varied_fields):
            return last[1]
        packed = np.concatenate([np.asarray(fields[name], np.float64).reshape(batch, -1)
                                 for name in self.varied_fields], axis=1) if fields else np.zeros((batch, 0))
        unique, inverse = np.unique(packed, axis=0, return_inverse=True)
        sizes = [int(np.prod(self.field_shapes[name])) for name in self.varied_fields]
        offsets = np.cumsum([0] + sizes)
        distinct = []
        for row in unique:
            values = {name: row[offsets[i]:offsets[i + 1]].reshape(self.field_shapes[name])
                      for i, name in enumerate(self.varied_fields)}
            distinct.append(self._model_for(row.tobytes(), values))
        models = [distinct[i] for i in np.asarray(inverse).reshape(-1)]
        self._last_batch[batch] = ({name: np.array(fields[name]) for name in self.varied_fields}, models)
        return models

    def rollout(self, fields: Dict[str, np.ndarray], state: np.ndarray, warmstart: np.ndarray,
                control: np.ndarray, nstep: int) -> Tuple[np.ndarray, np.ndarray]:
        """nstep physics steps of every env, holding control [B, ncontrol] fixed.

        Returns (states [B, nstep, nstate], sensordata [B, nstep, nsensordata]), float64.
        The warm start [B, nv] is given explicitly: left unset, rollout would start each env
        from whatever the thread's MjData held, and results would depend on thread order.
        """
        with self._lock:
            self._ensure_pool()
            models = self.models(fields)
            batch = state.shape[0]
            out_state = np.empty((batch, nstep, self.nstate))
            out_sensors = np.empty((batch, nstep, self.model.nsensordata))
            control = np.ascontiguousarray(np.broadcast_to(control[:, None, :], (batch, nstep, self.ncontrol)),
                                           dtype=np.float64)
            self._pool.rollout(models, self._datas, np.ascontiguousarray(state, np.float64), control,
                               control_spec=self.control_spec, skip_checks=True, nstep=nstep,
                               initial_warmstart=np.ascontiguousarray(warmstart, np.float64),
                               state=out_state, sensordata=out_sensors)
            self.calls += 1
            return out_state, out_sensors

    def close(self):
        if self._pool is not None:
            self._pool.close()
            self._pool = None


def flatten_batch(arrays: Sequence[np.ndarray], trailing_ndims: Sequence[int]):
    """Host arrays with the same leading batch dims (pure_callback's broadcast_all) -> [N, ...]
    each, plus the leading shape to restore (() when the call was not vmapped)."""
    lead = arrays[0].shape[:arrays[0].ndim - trailing_ndims[0]]
    flat = [np.asarray(a).reshape((-1,) + a.shape[a.ndim - n:]) for a, n in zip(arrays, trailing_ndims)]
    return flat, lead
