"""Reader of golden-vector files (`DRPG` versions 1 and 2, layout in `docs/bundle-v1.md`, "Golden
files"). Version 2 records end with the main policy's action."""

import struct
from dataclasses import dataclass
from typing import List, Optional

import numpy as np

from bundle_v1 import MAX_ACT, MAX_OBS, crc32

GOLDEN_MAGIC = b"DRPG"
GOLDEN_VERSION = 1
GOLDEN_VERSION_MAIN = 2
GOLDEN_HEADER_LEN = 16


class GoldenError(Exception):
    """A rejected golden file, named as `shield_core::golden::GoldenError`."""


def record_len(obs_dim, act_dim, version=GOLDEN_VERSION):
    return 4 * obs_dim + 8 * act_dim + 16 + (4 * act_dim if version == GOLDEN_VERSION_MAIN else 0)


@dataclass
class GoldenRecord:
    obs: np.ndarray  # float32 x obs_dim
    proposed: np.ndarray  # float32 x act_dim
    mode: str  # "Train" | "Eval"
    z_beta: Optional[int]  # bits of z_beta(obs, proposed); None when it returned an error
    action: List[int]  # bits, act_dim
    k: int  # bits
    decision_z_beta: int  # bits
    intervened: bool
    candidates: int
    # version 2: bits of main_action(obs) (act_dim), "error" when it returned an error; None in
    # version 1 files (not recorded)
    main: Optional[object] = None


@dataclass
class GoldenFile:
    version: int
    obs_dim: int
    act_dim: int
    bundle_crc: int
    records: List[GoldenRecord]


def parse(data: bytes) -> GoldenFile:
    if len(data) < 4:
        raise GoldenError("Size")
    content, crc = data[:-4], data[-4:]
    if len(content) < GOLDEN_HEADER_LEN:
        raise GoldenError("Size")
    if content[:4] != GOLDEN_MAGIC:
        raise GoldenError("BadMagic")
    version = struct.unpack_from("<H", content, 4)[0]
    if version not in (GOLDEN_VERSION, GOLDEN_VERSION_MAIN):
        raise GoldenError("UnsupportedVersion")
    od, ad = content[6], content[7]
    if not (1 <= od <= MAX_OBS and 1 <= ad <= MAX_ACT):
        raise GoldenError("Dims")
    bundle_crc, count = struct.unpack_from("<II", content, 8)
    rl = record_len(od, ad, version)
    body = content[GOLDEN_HEADER_LEN:]
    if len(body) != count * rl:
        raise GoldenError("Size")
    if struct.unpack("<I", crc)[0] != crc32(content):
        raise GoldenError("CrcMismatch")
    recs = []
    for i in range(count):
        r = body[i * rl : (i + 1) * rl]
        p = 0
        obs = np.frombuffer(r, "<f4", od, p).astype(np.float32)
        p += 4 * od
        prop = np.frombuffer(r, "<f4", ad, p).astype(np.float32)
        p += 4 * ad
        mode = "Eval" if r[p] == 1 else "Train"
        flags = r[p + 1]
        (zb,) = struct.unpack_from("<I", r, p + 2)
        p += 6
        action = list(struct.unpack_from(f"<{ad}I", r, p))
        p += 4 * ad
        k, dz = struct.unpack_from("<II", r, p)
        p += 8
        intervened, candidates = r[p] != 0, r[p + 1]
        p += 2
        main = None
        if version == GOLDEN_VERSION_MAIN:
            main = "error" if flags & 2 else list(struct.unpack_from(f"<{ad}I", r, p))
        recs.append(GoldenRecord(obs, prop, mode, None if flags & 1 else zb, action, k, dz,
                                 intervened, candidates, main))
    return GoldenFile(version, od, ad, bundle_crc, recs)


def load(path) -> GoldenFile:
    with open(path, "rb") as f:
        return parse(f.read())
