"""Reader of golden-vector files (`DRPG` v1, layout in `docs/bundle-v1.md`, "Golden files")."""

import struct
from dataclasses import dataclass
from typing import List, Optional

import numpy as np

from bundle_v1 import MAX_ACT, MAX_OBS, crc32

GOLDEN_MAGIC = b"DRPG"
GOLDEN_VERSION = 1
GOLDEN_HEADER_LEN = 16


class GoldenError(Exception):
    """A rejected golden file, named as `shield_core::golden::GoldenError`."""


def record_len(obs_dim, act_dim):
    return 4 * obs_dim + 8 * act_dim + 16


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


@dataclass
class GoldenFile:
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
    if struct.unpack_from("<H", content, 4)[0] != GOLDEN_VERSION:
        raise GoldenError("UnsupportedVersion")
    od, ad = content[6], content[7]
    if not (1 <= od <= MAX_OBS and 1 <= ad <= MAX_ACT):
        raise GoldenError("Dims")
    bundle_crc, count = struct.unpack_from("<II", content, 8)
    rl = record_len(od, ad)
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
        recs.append(GoldenRecord(obs, prop, mode, None if flags & 1 else zb, action, k, dz,
                                 intervened, candidates))
    return GoldenFile(od, ad, bundle_crc, recs)


def load(path) -> GoldenFile:
    with open(path, "rb") as f:
        return parse(f.read())
