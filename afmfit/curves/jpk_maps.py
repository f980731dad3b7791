"""Large JPK force maps made of a real map's curves, for tests and benchmarks (the public maps
have a few curves; afmfit must stream maps of thousands)."""

from __future__ import annotations

import zipfile
from pathlib import Path


def repeat_map(src: str | Path, dst: str | Path, n: int, edit=None) -> Path:
    """Write a JPK map of `n` curves made of the curves of the map `src` in turn (curve k is
    src's curve k mod its count): large maps for tests and benchmarks, the public ones
    having a few curves. ``edit(k, member, data) -> bytes`` may change curve k's members.
    """
    dst = Path(dst)
    with zipfile.ZipFile(src) as z:
        names = z.namelist()
        enums = sorted({int(x.split("/")[1]) for x in names
                        if x.startswith("index/") and x.split("/")[1].isdigit()})
        with zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as out:
            for x in names:
                if not x.startswith("index/"):
                    out.writestr(x, z.read(x))
            out.writestr("index/", b"")
            for k in range(n):
                pre = f"index/{enums[k % len(enums)]}/"
                for x in names:
                    if x.startswith(pre):
                        member = f"index/{k}/" + x[len(pre):]
                        data = z.read(x)
                        out.writestr(member, edit(k, member, data) if edit else data)
    return dst
