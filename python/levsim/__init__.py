"""levsim from Python: the levitated disk's model, its engines, the reference controller and
the recordings, computed by the same Rust code as the levsim programs (README, "From Python").

    import levsim
    m = levsim.Model()                       # levsim model
    ex = m.export()                          # Φ, Γ, C, P_ft, ū, ζ_trim, M, N as numpy arrays
    plant = levsim.Plant("carrier")          # the plant process's lockstep tick, in process
    run = plant.run(levsim.ReferenceController(), 30000)
    rec = levsim.read_recording("recordings/example-pulse.mcap")
    id = levsim.identify_closed_loop(["excited.mcap"], compare_model=True)
"""
from __future__ import annotations

import json
import os
from typing import Any, Callable, Dict, Mapping, Optional, Sequence, Union

import numpy as np

from . import _levsim

__all__ = ["Controller", "Model", "Plant", "ReferenceController", "identify_closed_loop", "read_recording"]

Config = Union[None, str, "os.PathLike[str]", Mapping[str, Any]]


def _config(config: Config) -> tuple:
    """(TOML text or None, JSON overrides or None) of a path, a TOML string or a dict."""
    if config is None:
        return None, None
    if isinstance(config, Mapping):
        return None, json.dumps(config)
    if isinstance(config, os.PathLike) or (isinstance(config, str) and "\n" not in config and os.path.exists(config)):
        with open(config, encoding="utf-8") as f:
            return f.read(), None
    if isinstance(config, str):
        return config, None
    raise TypeError(f"config must be a path, a TOML string or a dict, not {type(config).__name__}")


def _text(config: Config) -> Optional[str]:
    text, over = _config(config)
    if over is not None:
        raise TypeError("a controller configuration is a path or a TOML string")
    return text


_MATRICES = ("phi", "gamma", "c", "phi_ft", "gamma_ft", "c_ft", "m", "n", "k_a", "k_b", "k_c", "k_d")


class Model:
    """The plant model of a configuration (``levsim model``).

    ``config``: a TOML path, a TOML string, or a dict of overrides of the defaults, e.g.
    ``{"electrodes": {"gap_m": 138e-6}}``. ``controller``: the controller configuration whose
    loops the analysis and the export use (path or TOML string).
    """

    def __init__(self, config: Config = None, controller: Config = None) -> None:
        text, over = _config(config)
        self._report, self._export = _levsim.model_json(text, over, _text(controller))

    def export(self) -> Dict[str, Any]:
        """``levsim model --export``: matrices as numpy arrays (``phi``, ``gamma``, ``c``,
        ``phi_ft``, ``gamma_ft``, ``c_ft``, ``m``, ``n``, the controller's discretized law
        ``k_a`` … ``k_d`` with ``k_input`` and ``k_output``), ``u_bar``, ``zeta_trim`` (array), ``ts``, the state labels and notes."""
        d = json.loads(self._export)
        for k in _MATRICES:
            if k in d:
                d[k] = np.asarray(d[k], dtype=float)
        d["zeta_trim"] = np.asarray(d["zeta_trim"], dtype=float)
        return d

    def export_json(self) -> str:
        """The export document exactly as ``levsim model --export`` writes it."""
        return self._export

    def analysis(self) -> Dict[str, Any]:
        """``levsim model --json``: eigenvalues, trim, scale factors, gain intervals, the design
        checks (``design``), …"""
        return json.loads(self._report)

    def to_control(self) -> Dict[str, Any]:
        """python-control ``StateSpace`` objects with dt = ts: ``plant`` (ζ − ζ_trim from
        u − ū, 6×4), ``feedthrough`` (P_ft) and ``controller`` (the reference loops, u = K v)."""
        import control  # optional dependency

        e = self.export()
        ts = e["ts"]
        return {
            "plant": control.ss(e["phi"], e["gamma"], e["c"], np.zeros((6, 4)), ts),
            "feedthrough": control.ss(e["phi_ft"], e["gamma_ft"], e["c_ft"], np.zeros((6, 4)), ts),
            "controller": control.ss(e["k_a"], e["k_b"], e["k_c"], e["k_d"], ts),
        }


def _columns(d: Dict[str, bytes], n: int) -> Dict[str, np.ndarray]:
    shapes = {"zeta": 6, "q": 5, "q_dot": 5, "u": 4, "u_applied": 4}
    out = {k: np.frombuffer(d[k], dtype="<f8").reshape(n, w) for k, w in shapes.items()}
    out["flags"] = np.frombuffer(d["flags"], dtype="<u4")
    return out


class ReferenceController:
    """The reference controller (README, "The reference controller"), stepping in Rust.

    ``config``: controller configuration (path or TOML string); ``plant``: the plant
    configuration its trim and feedthrough taps come from (as for ``Model``)."""

    def __init__(self, config: Config = None, plant: Config = None) -> None:
        text, over = _config(plant)
        self._c = _levsim.ReferenceController(_text(config), text, over)

    def step(self, zeta: Sequence[float]) -> np.ndarray:
        """ζ[k] → u[k] (total DAC voltages, V) for the next sample."""
        return np.asarray(self._c.step(list(map(float, zeta))))

    def __call__(self, seq: int, zeta: Sequence[float]) -> np.ndarray:
        return np.asarray(self._c(int(seq), list(map(float, zeta))))


class Controller(ReferenceController):
    """A controller file stepping in Rust: the reference loops or a state-space law of any
    structure (docs/writing-your-own-controller.md), TOML or, by its ``.json`` extension,
    JSON. ``plant``: the plant configuration its trim and feedthrough taps come from."""

    def __init__(self, file: Union[str, "os.PathLike[str]"], plant: Config = None) -> None:
        path = os.fspath(file)
        with open(path, encoding="utf-8") as f:
            body = f.read()
        text, over = _config(plant)
        if path.lower().endswith(".json"):
            self._c = _levsim.ReferenceController(None, text, over, body)
        else:
            self._c = _levsim.ReferenceController(body, text, over)


class Plant:
    """The plant process's lockstep tick in this process: the same engines, realism,
    contact and faults as ``levsim-plant --lockstep``, no IPC.

    ``engine``: "sampled", "averaged" or "carrier"; ``config`` as for ``Model``;
    ``initial``: offsets such as ``"z=2e-6,phi=1e-5"`` or ``"rest"``; ``seed`` replaces the
    realism seed."""

    def __init__(self, engine: str = "sampled", config: Config = None, initial: Optional[str] = None, seed: Optional[int] = None) -> None:
        text, over = _config(config)
        self._p = _levsim.Plant(engine, text, over, initial, seed)

    @property
    def ts(self) -> float:
        """Sample period (s)."""
        return self._p.ts

    @property
    def seq(self) -> int:
        """Ticks stepped so far."""
        return self._p.seq

    def zeta(self) -> np.ndarray:
        """The current sample ζ[k] (V), shape (6,)."""
        return np.asarray(self._p.sample()[0])

    def step(self, u: Sequence[float]) -> np.ndarray:
        """Apply u (total DAC voltages u1…u4, V) over tick k; returns ζ[k+1], shape (6,)."""
        return np.asarray(self._p.step(list(map(float, u))))

    def truth(self) -> Dict[str, Any]:
        """What no DSP sees, at the current sample: ``q`` = [x, y, z, θ, φ] (m, rad),
        ``q_dot``, the command applied over the previous tick, and the flags."""
        q, q_dot, u, flags = self._p.truth()
        return {"q": np.asarray(q), "q_dot": np.asarray(q_dot), "u_applied": np.asarray(u), "flags": flags}

    def simulate(self, u: Any) -> Dict[str, np.ndarray]:
        """Open loop: apply each row of ``u`` (n × 4, V) for one tick. Returns ``zeta`` (the
        sample before each command, n × 6), ``q``, ``q_dot`` (n × 5), ``u``, ``u_applied``
        (n × 4) and ``flags`` (n). The GIL is released."""
        a = np.ascontiguousarray(np.asarray(u, dtype="<f8"))
        if a.ndim != 2 or a.shape[1] != 4:
            raise ValueError(f"u must have shape (n, 4), not {a.shape}")
        return _columns(self._p.simulate(a.tobytes()), a.shape[0])

    def run(self, controller: Union[ReferenceController, Callable[[int, np.ndarray], Sequence[float]]], n: int) -> Dict[str, np.ndarray]:
        """Closed loop for ``n`` ticks: ``controller(seq, zeta) -> u`` each tick (a
        ``ReferenceController`` steps in Rust, without the GIL). Returns the columns of
        ``simulate``."""
        n = int(n)
        if n < 0:
            raise ValueError("n must be ≥ 0")
        if isinstance(controller, ReferenceController):
            return _columns(self._p.run_reference(controller._c, n), n)
        if not callable(controller):
            raise TypeError("controller must be a ReferenceController or a callable f(seq, zeta) -> u")
        def f(seq: int, zeta: list) -> list:
            return [float(v) for v in controller(seq, np.asarray(zeta))]
        return _columns(self._p.run_callable(f, n), n)


_TOPICS = ("zeta", "u", "truth", "controller", "status", "events")


class Topics(dict):
    """The topics of a recording by name: ``"truth"`` and the channel's own ``"/truth"`` are
    the same key."""

    def __getitem__(self, key):
        return super().__getitem__(key.lstrip("/") if isinstance(key, str) else key)

    def __contains__(self, key):
        return super().__contains__(key.lstrip("/") if isinstance(key, str) else key)

    def get(self, key, default=None):
        return self[key] if key in self else default


def read_recording(
    path: Union[str, "os.PathLike[str]"], topics: Optional[Sequence[str]] = None, allow_damaged: bool = False
) -> Dict[str, Dict[str, np.ndarray]]:
    """A levsim recording as numpy columns, read in Rust: ``{topic: {field: array}}`` for
    ``zeta``, ``u``, ``truth``, ``controller``, ``status``, ``events`` (or only ``topics``).
    The keys are the channel names without their slash, and either spelling works, in
    ``topics`` and in the result: ``r["/truth"] is r["truth"]``. Arrays have one row per
    message; vector fields are 2-D. Protobuf and JSON recordings both read (each channel says
    its encoding). A truncated file is read up to its last complete chunk, with a warning. A
    damaged file (a chunk that fails its CRC, moved or copied chunks) raises ``ValueError``
    naming the damage, unless ``allow_damaged=True``: then its intact part is returned, with a
    warning that says what was skipped."""
    if topics is not None:
        topics = [t.lstrip("/") for t in topics]
        unknown = [t for t in topics if t not in _TOPICS]
        if unknown:
            raise ValueError(f"unknown topic(s) {unknown}: a recording has {list(_TOPICS)}")
    cols, notice, damage = _levsim.read_recording(os.fspath(path), topics)
    if damage and not allow_damaged:
        raise ValueError(f"{os.fspath(path)}: damaged: {damage}; pass allow_damaged=True to use what is intact")
    import warnings

    for said in (notice, damage):
        if said:
            warnings.warn(f"{os.fspath(path)}: {said}")
    return Topics(
        (t, {k: np.frombuffer(b, dtype=dt).reshape(shape) for k, (b, dt, shape) in fields.items()})
        for t, fields in cols.items()
    )


def identify_closed_loop(
    recordings: Sequence[Union[str, "os.PathLike[str]"]],
    config: Config = None,
    excitation: Config = None,
    feedthrough: Optional[Union[str, "os.PathLike[str]"]] = None,
    fit_max_hz: float = 30.0,
    max_order: int = 20,
    compare_model: bool = False,
) -> Dict[str, Any]:
    """The plant identified from recordings of excited closed-loop runs, as ``levsim identify
    --closed-loop`` writes it to ``id.json`` (docs/identification.md): the injection point,
    the sample accounting of each recording, the frequency response, the state-space fit
    and its poles, and with ``compare_model`` the comparison with the model of ``config``
    (default: the first recording's attached plant configuration). ``excitation``: the
    controller configuration whose ``[excitation]`` ran, for a controller that published no
    excitation telemetry; ``feedthrough``: the frozen-disk FIR (``levsim identify -o``)."""
    text, over = _config(config)
    doc = _levsim.identify_closed_loop_json(
        [os.fspath(r) for r in recordings],
        text,
        over,
        _text(excitation),
        os.fspath(feedthrough) if feedthrough is not None else None,
        float(fit_max_hz),
        int(max_order),
        bool(compare_model),
    )
    return json.loads(doc)
