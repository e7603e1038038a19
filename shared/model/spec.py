"""Model files: TOML, declarative, validated completely before anything runs.

Layout of a model file::

    [model]
    name = "fin-control"          # identifier-like, required
    rate_hz = 200.0               # tick rate, > 0, required
    duration_s = 5.0              # default length of an offline run
    description = "..."

    [[block]]
    name = "servo"                # unique within the model
    type = "fin_servo"            # a block type of the registry
    side = "vehicle"              # "vehicle" or "controller"; default by kind
    params = { K_m = 2.0 }        # anything left out takes the block's default
    inputs = { voltage_v = "servo_v" }   # every input port names a signal
    outputs = { angle_rad = "fin_rad" }  # optional; default "<block>.<port>"

    [log]
    signals = ["fin_rad", "servo_v"]     # or ["*"] for every signal
    decimation = 1                       # log every n-th tick

    [scale]                              # model uncertainty: factors on parameters
    "servo.K_m" = 1.1

    [[scope]]                            # a triggered target scope (auvrig.shared.scopes)
    name = "step"
    signals = ["fin_rad", "servo_v"]
    trigger = "fin_rad rising 0.1"
    pre = 100
    post = 400

The controller side never sees the plant: a controller-side block may read a
vehicle-side signal only when a sensor block produces it.
"""

from __future__ import annotations

import hashlib
import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from functools import cached_property
from importlib import resources
from pathlib import Path
from typing import Any

from ..blocks import block_type
from ..blocks.base import VEHICLE_KINDS, Block
from ..errors import AuvrigError, ModelError, ParamError
from ..params import ParamSpec
from ..scopes import ScopeDef, ScopeError, check_scope, check_scope_set
from ..tomlio import TomlChecker, parse_toml_text, path_exists, read_bounded
from .paramtable import ParamTable

#: a model file's size: thousands of blocks fit in far less
MAX_MODEL_BYTES = 1 << 20
MAX_RATE_HZ = 10_000.0
#: blocks in one model: far more than a vehicle needs, few enough to validate at once
MAX_BLOCKS = 2000
#: slower than this is no real-time model (a 10 s tick); 1e-300 Hz would overflow later
MIN_RATE_HZ = 0.1
#: longest run (s), 11.6 days: longer than any vehicle's battery; 1e300 s would never end
MAX_DURATION_S = 1e6
#: the most ticks one run may step: MAX_DURATION_S at 100 Hz, 7 to 15 minutes offline
#: here; 1e6 s at a 10 kHz rate would take a day and pass the bound in seconds
MAX_TICKS = 1e8


def too_many_ticks(duration_s: float, rate_hz: float) -> str | None:
    """Why a run of ``duration_s`` at ``rate_hz`` is refused (over :data:`MAX_TICKS`
    ticks), or None."""
    ticks = duration_s * rate_hz
    if ticks <= MAX_TICKS:
        return None
    return (f"{duration_s:g} s at {rate_hz:g} Hz is {ticks:.3g} ticks; a run steps at "
            f"most {MAX_TICKS:.0e} (at most {MAX_TICKS / rate_hz:g} s at this rate)")


_IDENT = re.compile(r"[A-Za-z_][A-Za-z0-9_-]{0,63}")
_SIGNAL = re.compile(r"[A-Za-z_][A-Za-z0-9_.]{0,127}")
_TOP_KEYS = {"model", "block", "log", "scale", "scope", "mission"}
_MODEL_KEYS = {"name", "rate_hz", "duration_s", "description"}
_BLOCK_KEYS = {"name", "type", "side", "params", "inputs", "outputs", "mavlink_id"}
#: a MAVLink parameter id a model file gives (``mavlink_id = { K = "FIN_K" }``)
_MAVLINK_ID = re.compile(r"[A-Z][A-Z0-9_]{0,15}")
_LOG_KEYS = {"signals", "decimation"}


@dataclass(frozen=True)
class BlockSpec:
    """One validated block: full parameter values (defaults filled in) and its wiring."""

    name: str
    type: str
    side: str
    params: dict[str, Any]
    inputs: dict[str, str]
    outputs: dict[str, str]
    #: parameter -> the MAVLink id the model file gives it (``mavlink_id``)
    mavlink_ids: dict[str, str] = field(default_factory=dict)

    @property
    def cls(self) -> type[Block]:
        return block_type(self.type)


@dataclass(frozen=True)
class ModelSpec:
    """A validated model. Build one with :func:`load_model` or :func:`parse_model`."""

    name: str
    rate_hz: float
    duration_s: float
    description: str
    blocks: tuple[BlockSpec, ...]
    log_signals: tuple[str, ...]
    log_decimation: int
    scale: dict[str, float]
    source_text: str
    source_name: str
    signal_units: dict[str, str] = field(default_factory=dict)
    #: the model's ``[[scope]]`` definitions
    scopes: tuple[ScopeDef, ...] = ()
    #: the model's ``[mission]``: MAVLink mission items, item 0 home
    #: (:mod:`auvrig.shared.mission`); empty when the file has none
    mission: tuple = ()

    @property
    def has_guidance(self) -> bool:
        """Whether a block flies missions (takes them between ticks: ``set_guidance``)."""
        return any(hasattr(b.cls, "set_guidance") for b in self.blocks)

    @property
    def dt_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def sha256(self) -> str:
        return hashlib.sha256(self.source_text.encode()).hexdigest()

    def block(self, name: str) -> BlockSpec:
        for b in self.blocks:
            if b.name == name:
                return b
        raise ParamError(f"model '{self.name}' has no block '{name}'")

    @property
    def mavlink_ids(self) -> dict[str, str]:
        """``block.param`` -> the MAVLink id the model file gives it (``mavlink_id``)."""
        return {f"{b.name}.{k}": v for b in self.blocks for k, v in b.mavlink_ids.items()}

    @cached_property
    def parameters(self) -> ParamTable:
        """This model's parameter table: names, schemas, values; checks change sets."""
        return ParamTable.of_model(self)

    def param_names(self) -> list[str]:
        return self.parameters.names()

    def text_with(self, values: dict[str, Any], note: str = "") -> str:
        """This model's file with ``block.param`` values set (comments are not kept;
        ``note`` becomes a comment at the top). The text is validated before return."""
        import tomli_w

        values = self.parameters.check(values)  # every value checked against its schema first
        doc = tomllib.loads(self.source_text)
        for block, changes in ParamTable.by_block(values).items():
            entry = next(b for b in doc.get("block", []) if b.get("name") == block)
            for pname, value in changes.items():
                entry.setdefault("params", {})[pname] = value.item() if hasattr(value, "item") \
                    else value
        head = "".join(f"# {line}\n" for line in note.splitlines())
        text = head + tomli_w.dumps(doc)
        parse_model(text, f"<{self.name} with values>")
        return text

    def param_spec(self, full_name: str) -> ParamSpec:
        """The schema of ``block.param`` (ParamError if there is no such parameter)."""
        return self.parameters.spec(full_name)

    def param_value(self, full_name: str) -> Any:
        self.parameters.spec(full_name)
        return self.parameters.defaults[full_name]

    def param_table(self) -> list[dict[str, Any]]:
        """Every parameter with its value and schema (``name``, ``value``, ``min`` ...)."""
        return self.parameters.rows()

    def with_params(self, values: dict[str, Any], scales: dict[str, float] | None = None
                    ) -> ModelSpec:
        """A copy with parameter values replaced (validated whole) and factors applied.

        ``values`` maps ``block.param`` to a value; ``scales`` maps a name or a
        glob (``vehicle.*dot``) to a factor on a float parameter. Either all
        changes are accepted or ParamError names the first bad one.
        """
        changes = ParamTable.by_block(self.parameters.check(values))
        for pattern, factor in (scales or {}).items():
            _check_factor(pattern, factor)
        blocks = [replace(b, params={**b.params, **changes[b.name]}) if b.name in changes
                  else b for b in self.blocks]
        blocks = _apply_scale(blocks, scales or {})
        # Ports may depend on parameters (a selector's options): check the wiring again.
        _check_wiring(blocks, TomlChecker(self.source_name, self.source_text, ModelError))
        return replace(self, blocks=tuple(blocks), scale={**self.scale, **(scales or {})})


# ---------------------------------------------------------------------------
def load_model(ref: str | Path) -> ModelSpec:
    """Load a model from a file path or a shipped preset name (``paper``, ``paper-pool`` ...)."""
    if not str(ref).strip():  # Path('') is '.', the folder one is in
        raise ModelError("a model is a file path or a preset name, not an empty one "
                         f"(presets: {', '.join(preset_names())})")
    path = Path(ref)
    exists = path_exists(path)
    if path.suffix == ".toml" or exists:
        if not exists:
            raise ModelError(f"{ref}: no such model file")
        return parse_model(read_bounded(path, "model file", MAX_MODEL_BYTES, ModelError),
                           str(ref))
    name = str(ref)
    if name not in preset_names():
        raise ModelError(f"'{name}' is neither a model file nor a preset "
                         f"(presets: {', '.join(preset_names())})")
    text = resources.files("auvrig.shared.presets").joinpath(f"{name}.toml").read_text()
    return parse_model(text, f"{name}.toml")


def preset_names() -> list[str]:
    files = resources.files("auvrig.shared.presets").iterdir()
    return sorted(f.name[:-5] for f in files if f.name.endswith(".toml"))


def parse_model(text: str | bytes, source: str = "<model>") -> ModelSpec:
    """Validate a model file's text completely; raise ModelError with one line on any fault."""
    text, doc = parse_toml_text(text, source, "model file", MAX_MODEL_BYTES, ModelError)
    try:
        return _build(doc, TomlChecker(source, text, ModelError))
    except ModelError:
        raise
    except AuvrigError as exc:
        raise ModelError(f"{source}: {exc}") from None
    except RecursionError:
        raise ModelError(f"{source}: model is nested too deeply") from None


def _build(doc: dict, chk: TomlChecker) -> ModelSpec:
    source, text = chk.source, chk.text
    chk.table(doc, "model file", _TOP_KEYS)
    if "model" not in doc:
        raise chk.err("", "missing [model] table")
    m = doc["model"]
    chk.table(m, "[model]", _MODEL_KEYS, "[model]")
    name = m.get("name")
    if not isinstance(name, str) or not _IDENT.fullmatch(name):
        raise chk.err("[model] name", f"must be an identifier, got {name!r}", "name")
    if "rate_hz" not in m:
        raise chk.err("[model]", "missing rate_hz", "[model]")
    rate = float(chk.number(m["rate_hz"], "[model] rate_hz", "rate_hz", positive=True))
    if not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise chk.err("[model] rate_hz", f"{rate:g} Hz is outside {MIN_RATE_HZ:g} to "
                      f"{MAX_RATE_HZ:g} Hz", "rate_hz")
    duration = float(chk.number(m.get("duration_s", 60.0), "[model] duration_s", "duration_s",
                                positive=True, hi=MAX_DURATION_S))
    if (why := too_many_ticks(duration, rate)) is not None:
        raise chk.err("[model] duration_s", why, "duration_s")
    desc = m.get("description", "")
    if not isinstance(desc, str):
        raise chk.err("[model] description", "must be a string", "description")

    raw_blocks = doc.get("block")
    if not isinstance(raw_blocks, list) or not raw_blocks:
        raise chk.err("", "no [[block]] entries")
    if len(raw_blocks) > MAX_BLOCKS:
        raise chk.err("", f"{len(raw_blocks)} blocks; a model may have at most {MAX_BLOCKS}")
    blocks: list[BlockSpec] = []
    seen: set[str] = set()
    for i, rb in enumerate(raw_blocks):
        blocks.append(_build_block(rb, i, seen, chk))
    given: dict[str, str] = {}
    for b in blocks:  # a MAVLink id the file gives names one parameter only
        for pname, pid in b.mavlink_ids.items():
            if pid in given:
                raise chk.err(f"block '{b.name}'", f"mavlink_id '{pid}' is also "
                              f"{given[pid]}'s", pid)
            given[pid] = f"{b.name}.{pname}"

    blocks = _apply_scale(blocks, {}, chk, doc.get("scale", {}))
    signal_units = _check_wiring(blocks, chk)

    log = doc.get("log", {})
    chk.table(log, "[log]", _LOG_KEYS, "[log]")
    sigs = log.get("signals", ["*"])
    if not isinstance(sigs, list) or not all(isinstance(s, str) for s in sigs):
        raise chk.err("[log] signals", "must be a list of signal names", "signals")
    if sigs == ["*"]:
        sigs = list(signal_units)
    if not sigs:  # a run logs at least one signal; an empty log has no columns to write
        raise chk.err("[log] signals", "names no signal (list at least one, or \"*\")",
                      "signals")
    for s in sigs:
        if s not in signal_units:
            raise chk.err("[log] signals", f"no block writes signal '{s}'", s)
    if len(set(sigs)) != len(sigs):
        raise chk.err("[log] signals", "lists a signal twice", "signals")
    dec = log.get("decimation", 1)
    if isinstance(dec, bool) or not isinstance(dec, int) or not 1 <= dec <= 1_000_000:
        raise chk.err("[log] decimation", f"must be a whole number >= 1, got {dec!r}",
                   "decimation")
    scale = {k: float(v) for k, v in doc.get("scale", {}).items()}
    scopes = []
    for raw in chk.tables(doc.get("scope", []), "[[scope]]", "[[scope]]"):
        try:
            scopes.append(check_scope(raw, signal_units))
        except ScopeError as exc:
            raise chk.err("[[scope]]", str(exc), f'"{raw.get("name")}"') from None
    try:
        check_scope_set(scopes)
    except ScopeError as exc:
        raise chk.err("[[scope]]", str(exc), "[[scope]]") from None
    mission: tuple = ()
    if "mission" in doc:
        from ..mission import MissionError, from_table

        try:
            mission = tuple(from_table(doc["mission"]))
        except MissionError as exc:
            raise chk.err("[mission]", str(exc), "[mission]") from None
    return ModelSpec(name=name, rate_hz=rate, duration_s=duration, description=desc,
                     blocks=tuple(blocks), log_signals=tuple(sigs), log_decimation=dec,
                     scale=scale, source_text=text, source_name=source,
                     signal_units=signal_units, scopes=tuple(scopes), mission=mission)


def _build_block(rb, index, seen, chk: TomlChecker) -> BlockSpec:
    where = f"block #{index + 1}"
    if not isinstance(rb, dict):
        raise chk.err(where, "must be a table")
    bname = rb.get("name")
    if not isinstance(bname, str) or not _IDENT.fullmatch(bname):
        raise chk.err(where, f"name must be an identifier, got {bname!r}")
    needle = f'"{bname}"'
    where = f"block '{bname}'"
    chk.table(rb, where, _BLOCK_KEYS, needle)
    if bname in seen:
        raise chk.err(where, "name used twice", needle)
    seen.add(bname)
    btype = rb.get("type")
    if not isinstance(btype, str):
        raise chk.err(where, "missing type", needle)
    try:
        cls = block_type(btype)
    except ModelError as exc:
        raise chk.err(where, str(exc), f'"{btype}"') from None
    params_in = rb.get("params", {})
    if not isinstance(params_in, dict):
        raise chk.err(where, "params must be a table", needle)
    params = cls.defaults()
    for key, value in params_in.items():
        try:
            spec = cls.param_spec(key)
            params[key] = spec.validate(value)
        except ParamError as exc:
            raise chk.err(where, str(exc), key) from None
    try:
        cls.check_params(params)
    except ParamError as exc:
        raise chk.err(where, str(exc), needle) from None
    side = rb.get("side", "vehicle" if cls.kind in VEHICLE_KINDS else "controller")
    if side not in ("vehicle", "controller"):
        raise chk.err(where, f"side must be 'vehicle' or 'controller', got {side!r}",
                   needle)
    in_ports, out_ports = cls.ports(params)
    wiring = {}
    for key, ports in (("inputs", in_ports), ("outputs", out_ports)):
        table = rb.get(key, {})
        if not isinstance(table, dict):
            raise chk.err(where, f"{key} must be a table", needle)
        names = {p.name for p in ports}
        for port, sig in table.items():
            if port not in names:
                raise chk.err(where, f"{key[:-1]} port '{port}' does not exist "
                           f"(ports: {', '.join(sorted(names)) or 'none'})", port)
            if not isinstance(sig, str) or not _SIGNAL.fullmatch(sig):
                raise chk.err(where, f"{key[:-1]} '{port}' must name a signal, "
                           f"got {sig!r}", port)
        wiring[key] = dict(table)
    outputs = {p.name: wiring["outputs"].get(p.name, f"{bname}.{p.name}") for p in out_ports}
    ids = rb.get("mavlink_id", {})
    if not isinstance(ids, dict):
        raise chk.err(where, "mavlink_id must be a table of PARAM = \"ID\"", needle)
    for pname, pid in ids.items():
        if pname not in params:
            raise chk.err(where, f"mavlink_id: block '{bname}' has no parameter '{pname}'",
                          pname)
        if not isinstance(pid, str) or not _MAVLINK_ID.fullmatch(pid) \
                or pid == "ARMING_CHECK":  # the endpoint's own (the start checks)
            raise chk.err(where, f"mavlink_id '{pname}': an id is 1-16 of A-Z, 0-9 and _, "
                          "starting with a letter, and not ARMING_CHECK; got "
                          f"{repr(pid)[:40]}", pname)
    return BlockSpec(name=bname, type=btype, side=side, params=params,
                     inputs=wiring["inputs"], outputs=outputs, mavlink_ids=dict(ids))


def _check_factor(pattern, factor):
    if isinstance(factor, bool) or not isinstance(factor, int | float) \
            or not math.isfinite(factor) or factor <= 0:
        raise ParamError(f"scale '{pattern}': factor must be a positive finite number, "
                         f"got {factor!r}")


def _apply_scale(blocks, scales, chk: TomlChecker | None = None, file_scale=None):
    """Multiply float parameters by factors; patterns may use * and ? globs."""
    from fnmatch import fnmatchcase

    if file_scale is not None and not isinstance(file_scale, dict):
        raise chk.err("[scale]", "must be a table of 'block.param' = factor",
                   "[scale]")
    table = dict(file_scale or {})
    table.update(scales)
    if not table:
        return blocks
    out = list(blocks)
    for pattern, factor in table.items():
        try:
            _check_factor(pattern, factor)
        except ParamError as exc:
            raise chk.err("[scale]", str(exc), pattern) if chk else exc from None
        hit = False
        for i, b in enumerate(out):
            for s in b.cls.params:
                full = f"{b.name}.{s.name}"
                if s.type == "float" and fnmatchcase(full, pattern):
                    hit = True
                    params = dict(out[i].params)
                    try:
                        params[s.name] = s.validate(params[s.name] * factor,
                                                    f"block '{b.name}' scaled by {factor:g}")
                    except ParamError as exc:
                        raise (chk.err("[scale]", str(exc), pattern) if chk
                               else exc) from None
                    out[i] = replace(out[i], params=params)
        if not hit:
            msg = f"'{pattern}' matches no float parameter"
            raise chk.err("[scale]", msg, pattern) if chk else ParamError(msg)
    return out


def _check_wiring(blocks: list[BlockSpec], chk: TomlChecker) -> dict[str, str]:
    """Check writers, readers, the vehicle/controller boundary and algebraic loops."""
    writer: dict[str, tuple[BlockSpec, str]] = {}
    units: dict[str, str] = {}
    for b in blocks:
        in_ports, out_ports = b.cls.ports(b.params)
        port_units = {p.name: p.units for p in out_ports}
        for port, sig in b.outputs.items():
            if sig in writer:
                other = writer[sig][0].name
                raise chk.err(f"block '{b.name}'",
                           f"signal '{sig}' has two writers ('{other}' and '{b.name}')", sig)
            writer[sig] = (b, port)
            units[sig] = port_units.get(port, "")
    for b in blocks:
        in_ports, _ = b.cls.ports(b.params)
        for p in in_ports:
            if p.name not in b.inputs:
                raise chk.err(f"block '{b.name}'", f"input '{p.name}' is not "
                           f"connected", f'"{b.name}"')
        for port, sig in b.inputs.items():
            if sig not in writer:
                raise chk.err(f"block '{b.name}'",
                           f"input '{port}' reads signal '{sig}' that no block writes", sig)
            src = writer[sig][0]
            if (b.side == "controller" and src.side == "vehicle"
                    and src.cls.kind != "sensor"):
                raise chk.err(f"block '{b.name}'",
                           f"controller reads '{sig}' straight from vehicle block "
                           f"'{src.name}' (only sensors cross to the controller)", sig)
    # Algebraic loops: edges into feedthrough blocks only.
    _dataflow_order(blocks, chk)
    return units


def execution_order(spec: ModelSpec, batch_values: dict[str, dict[str, Any]] | None = None
                    ) -> list[BlockSpec]:
    """Blocks in dataflow order: each feedthrough block after the writers of its inputs.
    ``batch_values`` (block -> per-vehicle values) count too: a block is feedthrough if
    it is for any vehicle of a batch."""
    return _dataflow_order(list(spec.blocks), batch_values=batch_values)


def _dataflow_order(blocks: list[BlockSpec], chk: TomlChecker | None = None,
                    batch_values: dict[str, dict[str, Any]] | None = None
                    ) -> list[BlockSpec]:
    """Depth-first post-order over "a feedthrough block reads its writers" (iterative: a
    chain of thousands of blocks is no deeper than one); a cycle is an algebraic loop,
    ModelError naming it."""
    writer = {sig: b for b in blocks for sig in b.outputs.values()}
    extra = batch_values or {}

    def deps(b: BlockSpec) -> list[BlockSpec]:
        if not b.cls.is_feedthrough({**b.params, **extra.get(b.name, {})}):
            return []
        return list({writer[s].name: writer[s] for s in b.inputs.values()}.values())

    state: dict[str, int] = {}  # 1: on the path, 2: placed
    order: list[BlockSpec] = []
    for root in blocks:
        if root.name in state:
            continue
        state[root.name] = 1
        path = [(root, iter(deps(root)))]
        while path:
            b, pending = path[-1]
            d = next(pending, None)
            if d is None:
                path.pop()
                state[b.name] = 2
                order.append(b)
            elif state.get(d.name) == 1:
                names = [x.name for x, _ in path]
                cyc = names[names.index(d.name):] + [d.name]
                raise (chk or TomlChecker("", "", ModelError)).err(
                    "", "algebraic loop without a state: " + " -> ".join(reversed(cyc)),
                    f'"{d.name}"')
            elif d.name not in state:
                state[d.name] = 1
                path.append((d, iter(deps(d))))
    return order
