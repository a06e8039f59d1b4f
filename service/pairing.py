"""Pairing stereo uploads: cam0 and cam1 files by shared file-name stem
(after removing left/right/cam0/cam1/L/R tokens), else by upload order."""
from __future__ import annotations

import re
from pathlib import PurePath

_SIDE_WORDS = re.compile(r"(?i)(left|right|cam[_-]?0|cam[_-]?1)")
_SIDE_LETTER = re.compile(r"(?i)(?:(?<=^)|(?<=[^a-z]))[lr](?=$|[^a-z])")


def pairing_key(name: str) -> str:
    """The part of a file name that both cameras of a pair share, e.g.
    ``left01.jpg`` and ``right01.jpg`` -> ``01``; ``img_L_003.png`` -> ``img__003``."""
    stem = PurePath(name).stem
    stem = _SIDE_WORDS.sub("", stem)
    stem = _SIDE_LETTER.sub("", stem)
    return stem.lower()


def pair_files(names0: list[str], names1: list[str]) -> list[tuple[int, int]]:
    """Index pairs (i0, i1), in cam0's order.

    By name when every key is unique on each side, both sides have the
    same key set and the keys carry digits (so the pairing is meaningful);
    otherwise by position. Raises ValueError when the counts differ.
    """
    if len(names0) != len(names1):
        raise ValueError(f"cam0 has {len(names0)} images but cam1 has {len(names1)}")
    k0 = [pairing_key(n) for n in names0]
    k1 = [pairing_key(n) for n in names1]
    by_name = (len(set(k0)) == len(k0) and len(set(k1)) == len(k1) and set(k0) == set(k1)
               and all(re.search(r"\d", k) for k in k0))
    if not by_name:
        return [(i, i) for i in range(len(names0))]
    where1 = {k: i for i, k in enumerate(k1)}
    return [(i, where1[k]) for i, k in enumerate(k0)]
