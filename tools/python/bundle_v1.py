"""Reader of shield bundles, format v1 (`docs/bundle-v1.md`): framing, CRC, postcard decode and
every validation rule of `shield_core::Bundle::parse`, raising errors named as the Rust variants.

Only the Python standard library and numpy. Tensors are kept as numpy arrays decoded from the
little-endian byte strings (`weights`, `bias`, ...); the raw bytes are kept too (`raw`).
"""

import zlib
from dataclasses import dataclass, field
from typing import List, Optional

import numpy as np

MAGIC = b"DRPB"
FORMAT_VERSION = 3  # the newest: a v1 body, an optional fault policy, a line-search rule (docs/bundle-v3.md)
FORMAT_V1 = 1
FORMAT_V2 = 2  # a v1 body followed by a fault policy (docs/bundle-v2.md)
# v3's rule byte: only values other than the scan (which v1 and v2 carry) are valid there.
LINE_SEARCH_RULES = {1: "Bisection"}
TABLE_ENTRY_LEN = 12
ANSWERS = ("SafeDefault", "HoldShield", "ExtrapolateShield", "HoldMeanCommand", "FilterSafeDefault", "Predict")
MAX_PREDICT_OBS = 16  # a predictor for more observation components is refused (predictor.rs)
MAX_PREDICT_KNOTS = 16
PREAMBLE_LEN = 10
CRC_LEN = 4

MAX_OBS = 64
MAX_ACT = 8
MAX_ROWS = 8
MAX_WIDTH = 256
MAX_LAYERS = 4
MAX_LINE_SEARCH_N = 100
MAX_TASK_NAME = 32
MAX_REVISION = 40

# Network ids, as `shield_core::NetId`.
TRUNK, MU_HEAD, LOG_SIGMA_HEAD, SHIELD, MAIN = "Trunk", "MuHead", "LogSigmaHead", "Shield", "Main"


class BundleError(Exception):
    """A rejected bundle. `variant` is the name of the `shield_core::BundleError` variant, `fields`
    its context (e.g. `net`, `layer`, `tensor`, `channel`, `index`)."""

    def __init__(self, variant, **fields):
        self.variant = variant
        self.fields = fields
        super().__init__(self.message())

    def message(self):
        """The text `shield_core::BundleError`'s Display prints."""
        f = dict(self.fields)
        f["net_name"] = NET_NAMES.get(f.get("net"), "")
        f["tensor_name"] = TENSOR_NAMES.get(f.get("tensor"), "")
        f["field_name"] = FIELD_NAMES.get(f.get("field"), "")
        return _MESSAGES[self.variant].format(**f)

    def __repr__(self):
        ctx = ", ".join(f"{k}: {v}" for k, v in self.fields.items())
        return f"{self.variant} {{ {ctx} }}" if self.fields else self.variant


NET_NAMES = {TRUNK: "DRC trunk", MU_HEAD: "DRC mean head", LOG_SIGMA_HEAD: "DRC log-sigma head",
             SHIELD: "shield policy", MAIN: "main policy"}
TENSOR_NAMES = {"Weights": "weights", "Bias": "bias", "Multiplier": "multiplier", "Shift": "shift",
                "Scale": "dequantization scale"}
FIELD_NAMES = {"ObsDim": "obs_dim", "ActDim": "act_dim", "Rows": "rows", "ActLow": "act_low",
               "ActHigh": "act_high", "ObsMean": "obs_mean", "ObsStd": "obs_std",
               "LogStd": "log_std_min/log_std_max", "PhiInvBeta": "phi_inv_beta", "Beta": "beta",
               "TrainThreshold": "train_threshold", "EvalThreshold": "eval_threshold",
               "Margin": "margin", "LineSearchN": "line_search_n"}

# The Display texts of shield_core::BundleError, so messages read the same from both readers.
_MESSAGES = {
    "TooShort": "bundle is only {len} bytes, shorter than the 14-byte preamble + CRC; is this a bundle file?",
    "BadMagic": 'bad magic: bundles start with "DRPB"; this is not a shield bundle',
    "UnsupportedVersion": "bundle format version {found} is not supported (this build reads versions 1 to 3); re-export with a matching host-trainer",
    "Truncated": "bundle truncated: preamble declares {declared} bytes but only {available} are present; re-copy or re-flash the file",
    "TrailingBytes": "{extra} trailing bytes after the CRC; pass exactly the bundle (see bundle_len) to parse",
    "CrcMismatch": "CRC mismatch (stored {stored:#010x}, computed {computed:#010x}): the bundle is corrupted",
    "Decode": "bundle body does not decode as its format version ({kind}); the file is corrupted or was written by an incompatible exporter",
    "UnusedBody": "bundle body decoded with {extra} bytes unused; the exporter and this build disagree on the format",
    "DimOutOfRange": "header {field_name} = {value} is out of range 1..={max}",
    "VectorLength": "header {field_name} has {found} entries, expected {expected}",
    "NonFiniteHeader": "header {field_name}[{index}] is NaN or infinite",
    "BoundsOrder": "action bound {index}: act_low must be < act_high",
    "NonPositiveStd": "observation normaliser obs_std[{index}] must be > 0",
    "LogStdOrder": "log_std_min must be < log_std_max",
    "BetaOutOfRange": "beta must lie in (0, 1)",
    "LineSearchN": "line_search_n must lie in 1..=100",
    "NegativeMargin": "quantization margin must be >= 0",
    "LayerCount": "{net_name} has {count} layers; 1..=4 are supported",
    "WidthOutOfRange": "{net_name} layer {layer}: width {width} is out of range 1..=256",
    "ShapeChain": "{net_name} layer {layer} takes {found} inputs but the previous layer gives {expected}",
    "InputWidth": "{net_name} takes {found} inputs, expected {expected}",
    "OutputWidth": "{net_name} gives {found} outputs, expected {expected}",
    "ByteCount": "{net_name} layer {layer}: {tensor_name} has {found} bytes, the shape needs {expected}",
    "PrecisionMismatch": "{net_name} layer {layer}: precision differs from the header's; one bundle is all f32 or all int8",
    "OutputStage": "{net_name} layer {layer}: wrong output stage (only the last layer of a head or policy dequantizes to f32)",
    "ShiftOutOfRange": "{net_name} layer {layer} channel {channel}: shift {shift} outside [-31, 30]; the exporter's multiplier is out of range",
    "NegativeMultiplier": "{net_name} layer {layer} channel {channel}: negative multiplier q",
    "AccumulatorBound": "{net_name} layer {layer} channel {channel}: n*127*255 + |bias| >= 2^31, the i32 accumulator could overflow; rescale the bias",
    "WeightOutOfRange": "{net_name} layer {layer}: weight {index} is -128; symmetric int8 weights lie in [-127, 127]",
    "NonFiniteTensor": "{net_name} layer {layer}: {tensor_name} element {index} is NaN or infinite",
    "BadInputScale": "{net_name}: input quantization scale must be finite and > 0",
    "ZeroPointMismatch": "{net_name} layer {layer}: input zero point differs from the producing layer's output zero point",
    "FaultTableLength": "fault policy: plausibility table has {found} bytes, obs_dim needs {expected} (12 per component)",
    "FaultTableNonFinite": "fault policy: plausibility table entry {component} is NaN or infinite",
    "FaultTableOrder": "fault policy: plausibility table entry {component} has low > high",
    "FaultTableStep": "fault policy: plausibility table entry {component} has a negative max_step",
    "SafeActionLength": "fault policy: safe action has {found} entries, expected {expected}",
    "SafeActionOutOfBounds": "fault policy: safe action component {index} is NaN or outside the action bounds",
    "LineSearchRule": "line-search rule {found} is not known (format v3 carries 1 = bisection; the scan is written as v1 or v2)",
    "PredictorMissing": "fault policy: the answer predict needs a predictor",
    "PredictorUnused": "fault policy: a predictor is stored only with the answer predict",
    "PredictorTooLarge": "fault policy: a predictor for {obs_dim} observation components; at most {max} are accepted",
    "PredictorKnots": "fault policy: predictor with {knots} knots per action component; 0 (linear) or 2 to 16 are accepted",
    "PredictorLength": "fault policy: predictor has {found} bytes, the dimensions need {expected} (4 per coefficient)",
    "PredictorNonFinite": "fault policy: predictor coefficient {index} is NaN or infinite",
    "PredictorTolerance": "fault policy: predictor tolerance of component {component} is negative",
}


class _DecodeError(Exception):
    """Internal: what postcard would report (`DecodeKind`)."""

    def __init__(self, kind):
        super().__init__(kind)
        self.kind = kind


def crc32(data: bytes) -> int:
    """CRC-32 (IEEE, reflected, polynomial 0xEDB88320, init and final xor 0xFFFFFFFF): zlib's."""
    return zlib.crc32(data) & 0xFFFFFFFF


# ---------------------------------------------------------------- postcard primitives


class _Cursor:
    def __init__(self, data: bytes):
        self.b = data
        self.pos = 0

    def byte(self) -> int:
        if self.pos >= len(self.b):
            raise _DecodeError("UnexpectedEnd")
        v = self.b[self.pos]
        self.pos += 1
        return v

    def take(self, n: int) -> bytes:
        if n > len(self.b) - self.pos:
            raise _DecodeError("UnexpectedEnd")
        v = self.b[self.pos : self.pos + n]
        self.pos += n
        return v

    def varint(self, bits: int) -> int:
        """Unsigned LEB128 as postcard reads a `bits`-wide integer: at most ceil(bits/7) bytes,
        and in a maximal-length encoding the last byte may only carry the remaining bits."""
        nmax = (bits + 6) // 7
        last_max = (1 << (bits % 7)) - 1
        out = 0
        for i in range(nmax):
            v = self.byte()
            out |= (v & 0x7F) << (7 * i)
            if v & 0x80 == 0:
                if i == nmax - 1 and v > last_max:
                    raise _DecodeError("BadVarint")
                return out
        raise _DecodeError("BadVarint")

    def u8(self) -> int:
        return self.byte()

    def i8(self) -> int:
        v = self.byte()
        return v - 256 if v >= 128 else v

    def u16(self) -> int:
        return self.varint(16)

    def u64(self) -> int:
        return self.varint(64)

    def usize(self) -> int:
        # Lengths are `usize` varints: u64 on 64-bit hosts (u32 on the 32-bit device).
        return self.varint(64)

    def f32(self) -> np.float32:
        return np.frombuffer(self.take(4), dtype="<f4")[0]

    def boolean(self) -> bool:
        v = self.byte()
        if v > 1:
            raise _DecodeError("BadTag")
        return v == 1

    def variant(self, n: int) -> int:
        """An enum discriminant (u32 varint); serde rejects unknown ones as `Invalid`."""
        v = self.varint(32)
        if v >= n:
            raise _DecodeError("Invalid")
        return v

    def option_tag(self) -> bool:
        v = self.byte()
        if v > 1:
            raise _DecodeError("BadTag")
        return v == 1

    def string(self, cap: int) -> str:
        n = self.usize()
        raw = self.take(n)
        try:
            s = raw.decode("utf-8")
        except UnicodeDecodeError:
            raise _DecodeError("BadString") from None
        if n > cap:  # heapless::String capacity, checked after UTF-8
            raise _DecodeError("Invalid")
        return s

    def byte_string(self) -> bytes:
        return self.take(self.usize())

    def vec_f32(self, cap: int) -> np.ndarray:
        n = self.usize()
        out = []
        for _ in range(n):
            out.append(self.f32())
            if len(out) > cap:  # heapless::Vec fails on the first push past capacity
                raise _DecodeError("Invalid")
        return np.array(out, dtype=np.float32)


# ---------------------------------------------------------------- the decoded structure


@dataclass
class Provenance:
    seed: int
    env_steps: int
    source_rev: str


@dataclass
class Header:
    precision: str  # "F32" | "Int8"
    rounding: str  # "Double" | "Single"
    task: str
    obs_dim: int
    act_dim: int
    rows: int
    act_low: np.ndarray
    act_high: np.ndarray
    obs_mean: np.ndarray
    obs_std: np.ndarray
    log_std_min: np.float32
    log_std_max: np.float32
    phi_inv_beta: np.float32
    beta: np.float32
    line_search_n: int
    train_threshold: np.float32
    eval_threshold: np.float32
    margin: np.float32
    provenance: Provenance


@dataclass
class Layer:
    n_in: int
    n_out: int
    relu: bool
    kind: str  # "F32" | "I8"
    raw: dict  # tensor name -> bytes as stored
    in_zero: int = 0  # I8 only
    output: Optional[str] = None  # I8 only: "Requant" | "Dequant"
    out_zero: int = 0  # I8 Requant only
    # decoded tensors (filled after validation)
    w: Optional[np.ndarray] = None  # [n_out, n_in], float32 or int64
    b: Optional[np.ndarray] = None  # float32 or int64
    q: Optional[np.ndarray] = None  # int64
    shift: Optional[np.ndarray] = None  # int64
    scale: Optional[np.ndarray] = None  # float32


@dataclass
class Network:
    input_scale: np.float32
    input_zero: int
    layers: List[Layer] = field(default_factory=list)


@dataclass
class Bundle:
    header: Header
    trunk: Network
    mu: Network
    log_sigma: Network
    shield: Network
    main: Optional[Network]
    crc: int
    size: int
    faults: Optional["FaultPolicy"] = None
    line_search: str = "Scan"  # format v3: "Bisection" (docs/bundle-v3.md)
    version: int = FORMAT_V1

    def nets(self):
        yield TRUNK, self.trunk
        yield MU_HEAD, self.mu
        yield LOG_SIGMA_HEAD, self.log_sigma
        yield SHIELD, self.shield
        if self.main is not None:
            yield MAIN, self.main


def _decode_header(c: _Cursor) -> Header:
    precision = ("F32", "Int8")[c.variant(2)]
    rounding = ("Double", "Single")[c.variant(2)]
    task = c.string(MAX_TASK_NAME)
    obs_dim, act_dim, rows = c.u8(), c.u8(), c.u8()
    act_low = c.vec_f32(MAX_ACT)
    act_high = c.vec_f32(MAX_ACT)
    obs_mean = c.vec_f32(MAX_OBS)
    obs_std = c.vec_f32(MAX_OBS)
    log_std_min, log_std_max, phi_inv_beta, beta = c.f32(), c.f32(), c.f32(), c.f32()
    line_search_n = c.u8()
    train_threshold, eval_threshold, margin = c.f32(), c.f32(), c.f32()
    prov = Provenance(c.u64(), c.u64(), c.string(MAX_REVISION))
    return Header(precision, rounding, task, obs_dim, act_dim, rows, act_low, act_high, obs_mean,
                  obs_std, log_std_min, log_std_max, phi_inv_beta, beta, line_search_n,
                  train_threshold, eval_threshold, margin, prov)


def _decode_layer(c: _Cursor) -> Layer:
    n_in, n_out, relu = c.u16(), c.u16(), c.boolean()
    if c.variant(2) == 0:  # Tensors::F32 { weights, bias }
        raw = {"Weights": c.byte_string(), "Bias": c.byte_string()}
        return Layer(n_in, n_out, relu, "F32", raw)
    # Tensors::I8 { weights, bias, in_zero, output }
    raw = {"Weights": c.byte_string(), "Bias": c.byte_string()}
    in_zero = c.i8()
    if c.variant(2) == 0:  # I8Output::Requant { multiplier, shift, out_zero }
        raw["Multiplier"] = c.byte_string()
        raw["Shift"] = c.byte_string()
        out_zero = c.i8()
        return Layer(n_in, n_out, relu, "I8", raw, in_zero, "Requant", out_zero)
    raw["Scale"] = c.byte_string()  # I8Output::Dequant { scale }
    return Layer(n_in, n_out, relu, "I8", raw, in_zero, "Dequant")


@dataclass
class FaultPolicy:
    """Format v2: the plausibility table (per component low, high, max_step) and the answer."""
    table: bytes
    stuck_frames: int
    repair: int
    repair_frames: int
    answer: str
    frames: int
    safe_action: np.ndarray
    low: np.ndarray = None
    high: np.ndarray = None
    max_step: np.ndarray = None
    # Answer "Predict" only: the predictor that follows the policy (knots, coefficient bytes),
    # and after validation its coefficients A (n x n), B (n x inputs), c (n) and its tolerance
    # (n; 0: the component is not checked against the prediction), f32.
    knots: int = None
    model: bytes = None
    a: np.ndarray = None
    b: np.ndarray = None
    c: np.ndarray = None
    tolerance: np.ndarray = None


def _decode_faults(c: _Cursor) -> FaultPolicy:
    table = c.byte_string()
    stuck, repair, repair_frames = c.u8(), c.u8(), c.u16()
    answer = ANSWERS[c.variant(len(ANSWERS))]
    frames = 0 if answer == "SafeDefault" else c.u16()
    safe = c.vec_f32(MAX_ACT)
    f = FaultPolicy(table, stuck, repair, repair_frames, answer, frames, safe)
    if answer == "Predict":  # the predictor follows the policy (docs/bundle-v2.md, section 2)
        f.knots = c.u8()
        f.model = c.byte_string()
    return f


def _decode_network(c: _Cursor) -> Network:
    input_scale = c.f32()
    input_zero = c.i8()
    n = c.usize()
    layers = []
    for _ in range(n):
        layers.append(_decode_layer(c))
        if len(layers) > MAX_LAYERS:
            raise _DecodeError("Invalid")
    return Network(input_scale, input_zero, layers)


# ---------------------------------------------------------------- parse


def bundle_len(data: bytes) -> int:
    """Total length the preamble declares (TooShort, BadMagic, UnsupportedVersion)."""
    if len(data) < PREAMBLE_LEN + CRC_LEN:
        raise BundleError("TooShort", len=len(data))
    if data[0:4] != MAGIC:
        raise BundleError("BadMagic")
    version = int.from_bytes(data[4:6], "little")
    if version not in (FORMAT_V1, FORMAT_V2, FORMAT_VERSION):
        raise BundleError("UnsupportedVersion", found=version)
    return int.from_bytes(data[6:10], "little") + PREAMBLE_LEN + CRC_LEN


def parse(data: bytes) -> Bundle:
    """Parse and validate exactly as `Bundle::parse`; raise `BundleError` on the first failure."""
    data = bytes(data)
    total = bundle_len(data)
    if total > len(data):
        raise BundleError("Truncated", declared=min(total, 0xFFFFFFFF), available=len(data))
    if total < len(data):
        raise BundleError("TrailingBytes", extra=len(data) - total)
    content = data[: total - CRC_LEN]
    stored = int.from_bytes(data[total - CRC_LEN : total], "little")
    computed = crc32(content)
    if stored != computed:
        raise BundleError("CrcMismatch", stored=stored, computed=computed)
    c = _Cursor(content[PREAMBLE_LEN:])
    try:
        header = _decode_header(c)
        trunk = _decode_network(c)
        mu = _decode_network(c)
        log_sigma = _decode_network(c)
        shield = _decode_network(c)
        main = _decode_network(c) if c.option_tag() else None
        version = int.from_bytes(content[4:6], "little")
        faults, rule_byte = None, None
        if version == FORMAT_V2:
            faults = _decode_faults(c)
        elif version == FORMAT_VERSION:  # an optional policy, then the rule byte
            faults = _decode_faults(c) if c.option_tag() else None
            rule_byte = c.u8()
    except _DecodeError as e:
        raise BundleError("Decode", kind=e.kind) from None
    if c.pos != len(c.b):
        raise BundleError("UnusedBody", extra=len(c.b) - c.pos)
    b = Bundle(header, trunk, mu, log_sigma, shield, main, stored, len(data), faults,
               version=version)
    validate(b)
    if rule_byte is not None:  # after every other check, as parse.rs's check_rule
        if rule_byte not in LINE_SEARCH_RULES:
            raise BundleError("LineSearchRule", found=rule_byte)
        b.line_search = LINE_SEARCH_RULES[rule_byte]
    _decode_tensors(b)
    return b


# ---------------------------------------------------------------- validation (parse.rs order)


def _finite_index(v):
    bad = np.flatnonzero(~np.isfinite(v))
    return int(bad[0]) if bad.size else None


def _validate_header(h: Header):
    for fld, value, mx in (("ObsDim", h.obs_dim, MAX_OBS), ("ActDim", h.act_dim, MAX_ACT),
                           ("Rows", h.rows, MAX_ROWS)):
        if value == 0 or value > mx:
            raise BundleError("DimOutOfRange", field=fld, value=value, max=mx)
    for fld, v, n in (("ActLow", h.act_low, h.act_dim), ("ActHigh", h.act_high, h.act_dim),
                      ("ObsMean", h.obs_mean, h.obs_dim), ("ObsStd", h.obs_std, h.obs_dim)):
        if len(v) != n:
            raise BundleError("VectorLength", field=fld, expected=n, found=len(v))
        i = _finite_index(v)
        if i is not None:
            raise BundleError("NonFiniteHeader", field=fld, index=i)
    for i, (lo, hi) in enumerate(zip(h.act_low, h.act_high)):
        if lo >= hi:
            raise BundleError("BoundsOrder", index=i)
    for i, s in enumerate(h.obs_std):
        if s <= 0.0:
            raise BundleError("NonPositiveStd", index=i)
    for fld, x in (("LogStd", h.log_std_min), ("LogStd", h.log_std_max),
                   ("PhiInvBeta", h.phi_inv_beta), ("Beta", h.beta),
                   ("TrainThreshold", h.train_threshold), ("EvalThreshold", h.eval_threshold),
                   ("Margin", h.margin)):
        if not np.isfinite(x):
            raise BundleError("NonFiniteHeader", field=fld, index=0)
    if h.log_std_min >= h.log_std_max:
        raise BundleError("LogStdOrder")
    if not (h.beta > 0.0 and h.beta < 1.0):
        raise BundleError("BetaOutOfRange")
    if h.line_search_n == 0 or h.line_search_n > MAX_LINE_SEARCH_N:
        raise BundleError("LineSearchN")
    if h.margin < 0.0:
        raise BundleError("NegativeMargin")


def _validate_network(net: Network, nid, prec, n_in, n_out, dequant_last, feed_zero):
    count = len(net.layers)
    if count == 0 or count > MAX_LAYERS:
        raise BundleError("LayerCount", net=nid, count=count)
    if prec == "Int8":
        if not (np.isfinite(net.input_scale) and net.input_scale > 0.0):
            raise BundleError("BadInputScale", net=nid)
        if feed_zero is not None and feed_zero != net.input_zero:
            raise BundleError("ZeroPointMismatch", net=nid, layer=0)
    width, zero = n_in, net.input_zero
    for li, layer in enumerate(net.layers):
        for w in (layer.n_in, layer.n_out):
            if w == 0 or w > MAX_WIDTH:
                raise BundleError("WidthOutOfRange", net=nid, layer=li, width=w)
        if layer.n_in != width:
            if li == 0:
                raise BundleError("InputWidth", net=nid, expected=width, found=layer.n_in)
            raise BundleError("ShapeChain", net=nid, layer=li, expected=width, found=layer.n_in)
        is_last = li + 1 == count
        ni, no = layer.n_in, layer.n_out

        def nbytes(tensor, expected):
            found = len(layer.raw[tensor])
            if found != expected:
                raise BundleError("ByteCount", net=nid, layer=li, tensor=tensor,
                                  expected=expected, found=found)

        def finite(tensor):
            i = _finite_index(np.frombuffer(layer.raw[tensor], dtype="<f4"))
            if i is not None:
                raise BundleError("NonFiniteTensor", net=nid, layer=li, tensor=tensor, index=i)

        if layer.kind == "F32" and prec == "F32":
            nbytes("Weights", 4 * ni * no)
            nbytes("Bias", 4 * no)
            finite("Weights")
            finite("Bias")
        elif layer.kind == "I8" and prec == "Int8":
            if layer.in_zero != zero:
                raise BundleError("ZeroPointMismatch", net=nid, layer=li)
            nbytes("Weights", ni * no)
            w = np.frombuffer(layer.raw["Weights"], dtype=np.int8)
            bad = np.flatnonzero(w == -128)
            if bad.size:
                raise BundleError("WeightOutOfRange", net=nid, layer=li, index=int(bad[0]))
            nbytes("Bias", 4 * no)
            bias = np.frombuffer(layer.raw["Bias"], dtype="<i4").astype(np.int64)
            over = np.flatnonzero(ni * 127 * 255 + np.abs(bias) >= 1 << 31)
            if over.size:
                raise BundleError("AccumulatorBound", net=nid, layer=li, channel=int(over[0]))
            last_dequant = is_last and dequant_last
            if layer.output == "Requant" and not last_dequant:
                nbytes("Multiplier", 4 * no)
                nbytes("Shift", no)
                q = np.frombuffer(layer.raw["Multiplier"], dtype="<i4")
                neg = np.flatnonzero(q < 0)
                if neg.size:
                    raise BundleError("NegativeMultiplier", net=nid, layer=li, channel=int(neg[0]))
                s = np.frombuffer(layer.raw["Shift"], dtype=np.int8)
                out = np.flatnonzero((s < -31) | (s > 30))
                if out.size:
                    raise BundleError("ShiftOutOfRange", net=nid, layer=li, channel=int(out[0]),
                                      shift=int(s[out[0]]))
                zero = layer.out_zero
            elif layer.output == "Dequant" and last_dequant:
                nbytes("Scale", 4 * no)
                finite("Scale")
            else:
                raise BundleError("OutputStage", net=nid, layer=li)
        else:
            raise BundleError("PrecisionMismatch", net=nid, layer=li)
        width = no
    if n_out is not None and width != n_out:
        raise BundleError("OutputWidth", net=nid, expected=n_out, found=width)
    return width, zero


def validate(b: Bundle):
    """Every semantic check of `validate` in `shield-core/src/bundle/parse.rs`, in its order."""
    h = b.header
    _validate_header(h)
    prec = h.precision
    width, zero = _validate_network(b.trunk, TRUNK, prec, h.obs_dim + h.act_dim, None, False, None)
    _validate_network(b.mu, MU_HEAD, prec, width, h.rows, True, zero)
    _validate_network(b.log_sigma, LOG_SIGMA_HEAD, prec, width, h.rows, True, zero)
    _validate_network(b.shield, SHIELD, prec, h.obs_dim, h.act_dim, True, None)
    if b.main is not None:
        _validate_network(b.main, MAIN, prec, h.obs_dim, h.act_dim, True, None)
    if b.faults is not None:
        _validate_faults(b.faults, h)


def _validate_faults(f: FaultPolicy, h: Header):
    """Format v2's fault policy (`validate_faults` in parse.rs)."""
    if len(f.table) != TABLE_ENTRY_LEN * h.obs_dim:
        raise BundleError("FaultTableLength", expected=TABLE_ENTRY_LEN * h.obs_dim, found=len(f.table))
    t = np.frombuffer(f.table, dtype="<f4").astype(np.float32).reshape(h.obs_dim, 3)
    for i, (low, high, step) in enumerate(t):
        if not (np.isfinite(low) and np.isfinite(high) and np.isfinite(step)):
            raise BundleError("FaultTableNonFinite", component=i)
        if low > high:
            raise BundleError("FaultTableOrder", component=i)
        if step < 0:
            raise BundleError("FaultTableStep", component=i)
    if len(f.safe_action) != h.act_dim:
        raise BundleError("SafeActionLength", expected=h.act_dim, found=len(f.safe_action))
    for i, a in enumerate(f.safe_action):
        if not (a >= h.act_low[i] and a <= h.act_high[i]):
            raise BundleError("SafeActionOutOfBounds", index=i)
    f.low, f.high, f.max_step = t[:, 0].copy(), t[:, 1].copy(), t[:, 2].copy()
    if f.answer == "Predict":
        _validate_predictor(f, h)


def predictor_inputs(act_dim: int, knots: int) -> int:
    """Inputs of the predictor's input map phi(a) (`predictor_inputs` in predictor.rs)."""
    return act_dim if knots == 0 else act_dim * knots


def _validate_predictor(f: FaultPolicy, h: Header):
    """`validate_predictor` in parse.rs (the parser only reads a predictor after `Predict`)."""
    n = h.obs_dim
    if n > MAX_PREDICT_OBS:
        raise BundleError("PredictorTooLarge", obs_dim=n, max=MAX_PREDICT_OBS)
    if f.knots == 1 or f.knots > MAX_PREDICT_KNOTS:
        raise BundleError("PredictorKnots", knots=f.knots)
    inputs = predictor_inputs(h.act_dim, f.knots)
    need = 4 * n * (n + inputs + 2)
    if len(f.model) != need:
        raise BundleError("PredictorLength", expected=need, found=len(f.model))
    w = np.frombuffer(f.model, dtype="<f4").astype(np.float32)
    bad = np.flatnonzero(~np.isfinite(w))
    if len(bad):
        raise BundleError("PredictorNonFinite", index=int(bad[0]))
    tol = w[n * (n + inputs + 1) :]
    neg = np.flatnonzero(tol < 0)
    if len(neg):
        raise BundleError("PredictorTolerance", component=int(neg[0]))
    f.a = w[: n * n].reshape(n, n).copy()
    f.b = w[n * n : n * (n + inputs)].reshape(n, inputs).copy()
    f.c = w[n * (n + inputs) : n * (n + inputs + 1)].copy()
    f.tolerance = tol.copy()


def _decode_tensors(b: Bundle):
    for _, net in b.nets():
        for l in net.layers:
            r = l.raw
            if l.kind == "F32":
                l.w = np.frombuffer(r["Weights"], dtype="<f4").astype(np.float32).reshape(l.n_out, l.n_in)
                l.b = np.frombuffer(r["Bias"], dtype="<f4").astype(np.float32)
            else:
                l.w = np.frombuffer(r["Weights"], dtype=np.int8).astype(np.int64).reshape(l.n_out, l.n_in)
                l.b = np.frombuffer(r["Bias"], dtype="<i4").astype(np.int64)
                if l.output == "Requant":
                    l.q = np.frombuffer(r["Multiplier"], dtype="<i4").astype(np.int64)
                    l.shift = np.frombuffer(r["Shift"], dtype=np.int8).astype(np.int64)
                else:
                    l.scale = np.frombuffer(r["Scale"], dtype="<f4").astype(np.float32)


def load(path) -> Bundle:
    with open(path, "rb") as f:
        return parse(f.read())
