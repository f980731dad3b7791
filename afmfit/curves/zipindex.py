"""A zip archive read through a compact index of its central directory.

:mod:`zipfile` keeps a :class:`zipfile.ZipInfo` object per member, about 0.5 kB each: a JPK
force map has some twenty members a curve, so the open archive of a 1024-curve map held
13 MB (``benchmarks/force_map.py``: its peak memory grew ~18 kB a curve). This reader keeps,
per member, its name and five integers in arrays (offset, sizes, method, CRC), and reads a
member by its local header, inflating it with :mod:`zlib` and checking its size and CRC.

It reads what JPK instruments write (stored or deflated members, zip64 records, data
descriptors) and raises :class:`ZipNotUnderstood` on anything else (encryption, other
compression methods, data before the archive, split archives, a bad signature or CRC), for the
caller to fall back on :mod:`zipfile` or afmformats.
"""

from __future__ import annotations

import os
import struct
import threading
import zlib
from array import array
from pathlib import Path

__all__ = ["ZipIndex", "ZipNotUnderstood"]

_EOCD = struct.Struct("<IHHHHIIH")              # end of central directory record
_EOCD64_LOCATOR = struct.Struct("<IIQI")
_EOCD64 = struct.Struct("<IQHHIIQQQQ")
_CENTRAL = struct.Struct("<IHHHHHHIIIHHHHHII")  # central directory file header
_LOCAL = struct.Struct("<IHHHHHIIIHH")          # local file header
_SIG_EOCD, _SIG_LOC64, _SIG_EOCD64 = 0x06054B50, 0x07064B50, 0x06064B50
_SIG_CENTRAL, _SIG_LOCAL = 0x02014B50, 0x04034B50
_STORED, _DEFLATED = 0, 8
_MAX_COMMENT = 0xFFFF


class ZipNotUnderstood(ValueError):
    """The archive uses a zip feature this reader does not handle (or is damaged)."""


def _zip64_extra(extra: bytes, usize: int, csize: int, offset: int) -> tuple[int, int, int]:
    """The sizes and offset a zip64 extra field replaces (those stored as 0xFFFFFFFF)."""
    i = 0
    while i + 4 <= len(extra):
        head, size = struct.unpack_from("<HH", extra, i)
        if head == 0x0001:
            values = list(struct.unpack_from(f"<{size // 8}Q", extra, i + 4))
            if usize == 0xFFFFFFFF:
                usize = values.pop(0)
            if csize == 0xFFFFFFFF:
                csize = values.pop(0)
            if offset == 0xFFFFFFFF:
                offset = values.pop(0)
            return usize, csize, offset
        i += 4 + size
    raise ZipNotUnderstood("a zip64 member without its zip64 extra field")


class ZipIndex:
    """The members of a zip archive: :meth:`namelist`, :meth:`read`, ``name in archive``.

    Parameters
    ----------
    path : path-like
        The archive.

    Raises
    ------
    ZipNotUnderstood
        A zip feature outside what this reader handles, or a damaged archive.
    OSError
        The file cannot be read.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._file = open(self.path, "rb")  # noqa: SIM115 - closed by close()
        self._lock = threading.Lock()
        try:
            self._read_directory()
        except (struct.error, UnicodeDecodeError, IndexError) as exc:
            self._file.close()
            raise ZipNotUnderstood(f"damaged central directory ({exc})") from None
        except BaseException:
            self._file.close()
            raise

    def _read_directory(self) -> None:
        f = self._file
        size = f.seek(0, os.SEEK_END)
        tail_len = min(size, _EOCD.size + _MAX_COMMENT)
        f.seek(size - tail_len)
        tail = f.read(tail_len)
        at = tail.rfind(struct.pack("<I", _SIG_EOCD))
        if at < 0 or at + _EOCD.size > len(tail):
            raise ZipNotUnderstood("no end of central directory record")
        (_, disk, disk_cd, n_disk, n_total, cd_size, cd_offset,
         _comment) = _EOCD.unpack_from(tail, at)
        eocd_pos = size - tail_len + at
        cd_end = eocd_pos  # where the central directory must end
        loc = at - _EOCD64_LOCATOR.size
        if loc >= 0 and _EOCD64_LOCATOR.unpack_from(tail, loc)[0] == _SIG_LOC64:
            _, _, rec_off, disks = _EOCD64_LOCATOR.unpack_from(tail, loc)
            f.seek(rec_off)
            rec = f.read(_EOCD64.size)
            (sig, _, _, _, disk, disk_cd, n_disk, n_total, cd_size,
             cd_offset) = _EOCD64.unpack(rec)
            if sig != _SIG_EOCD64 or disks != 1:
                raise ZipNotUnderstood("a zip64 end record this reader does not handle")
            cd_end = rec_off
        if disk != 0 or disk_cd != 0 or n_disk != n_total:
            raise ZipNotUnderstood("a split (multi-disk) archive")
        if cd_offset + cd_size != cd_end:
            raise ZipNotUnderstood("data before the archive, or a damaged directory")
        f.seek(cd_offset)
        cd = f.read(cd_size)
        names: list[str] = []
        offset, csize, usize = array("q"), array("q"), array("q")
        method, crc = array("B"), array("L")
        pos = 0
        for _ in range(n_total):
            (sig, _, _, flags, meth, _, _, c, cs, us, nlen, elen, clen, _, _, _,
             off) = _CENTRAL.unpack_from(cd, pos)
            if sig != _SIG_CENTRAL:
                raise ZipNotUnderstood("a bad central directory signature")
            raw = cd[pos + _CENTRAL.size:pos + _CENTRAL.size + nlen]
            if 0xFFFFFFFF in (cs, us, off):
                extra = cd[pos + _CENTRAL.size + nlen:pos + _CENTRAL.size + nlen + elen]
                us, cs, off = _zip64_extra(extra, us, cs, off)
            if flags & 0x1:
                raise ZipNotUnderstood("an encrypted member")
            if meth not in (_STORED, _DEFLATED):
                raise ZipNotUnderstood(f"compression method {meth}")
            # zipfile's member names: UTF-8 when flagged, else code page 437, cut at a NUL
            name = raw.decode("utf-8" if flags & 0x800 else "cp437")
            names.append(name.split("\x00", 1)[0] if "\x00" in name else name)
            offset.append(off)
            csize.append(cs)
            usize.append(us)
            method.append(meth)
            crc.append(c)
            pos += _CENTRAL.size + nlen + elen + clen
        self._names = names
        # as zipfile's NameToInfo: a repeated name means its last member
        self._index = {name: i for i, name in enumerate(names)}
        self._offset, self._csize, self._usize = offset, csize, usize
        self._method, self._crc = method, crc

    def namelist(self) -> list[str]:
        """Member names in central-directory order (as :meth:`zipfile.ZipFile.namelist`)."""
        return list(self._names)

    def __contains__(self, name: str) -> bool:
        return name in self._index

    def read(self, name: str) -> bytes:
        """The bytes of member `name` (KeyError when absent; ZipNotUnderstood on a bad
        local header, size or CRC)."""
        i = self._index[name]
        off, cs = self._offset[i], self._csize[i]
        with self._lock:  # one file position for every thread of the process
            self._file.seek(off)
            head = self._file.read(_LOCAL.size)
            if len(head) < _LOCAL.size:
                raise ZipNotUnderstood(f"{name}: the archive ends in its header")
            sig, _, _, _, _, _, _, _, _, nlen, elen = _LOCAL.unpack(head)
            if sig != _SIG_LOCAL:
                raise ZipNotUnderstood(f"{name}: a bad local header signature")
            self._file.seek(off + _LOCAL.size + nlen + elen)
            data = self._file.read(cs)
        if len(data) != cs:
            raise ZipNotUnderstood(f"{name}: the archive ends in its data")
        if self._method[i] == _DEFLATED:
            try:
                data = zlib.decompress(data, -15)
            except zlib.error as exc:
                raise ZipNotUnderstood(f"{name}: {exc}") from None
        if len(data) != self._usize[i] or zlib.crc32(data) != self._crc[i]:
            raise ZipNotUnderstood(f"{name}: size or CRC does not match the directory")
        return data

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> ZipIndex:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
