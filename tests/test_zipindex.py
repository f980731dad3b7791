"""The compact zip reader of the JPK reader against :mod:`zipfile` (the reference).

Every JPK test file reads the same through both (names in order, every member's bytes); a
zip64 archive, damaged and unusual archives are declined or caught as zipfile would catch
them, and the JPK reader then falls back on zipfile.
"""

from __future__ import annotations

import struct
import threading
import zipfile
from pathlib import Path

import pytest

from afmfit.curves import jpk
from afmfit.curves.zipindex import ZipIndex, ZipNotUnderstood, _zip64_extra

DATA = Path(__file__).parent / "data"
FILES = sorted(p for p in DATA.iterdir() if p.suffix.startswith(".jpk"))


def test_there_are_jpk_files():
    assert len(FILES) >= 8


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_reads_what_zipfile_reads(path):
    with zipfile.ZipFile(path) as zf, ZipIndex(path) as zi:
        names = zf.namelist()
        assert zi.namelist() == names
        for name in names:
            assert zi.read(name) == zf.read(name)
            assert name in zi
        assert "not/a/member" not in zi
        with pytest.raises(KeyError):
            zi.read("not/a/member")


def test_a_zip64_archive(tmp_path):
    """More than 65 535 members: zipfile writes the zip64 end records."""
    path = tmp_path / "many.zip"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for i in range(65_600):
            zf.writestr(f"m/{i}", b"x" * (i % 7))
    with zipfile.ZipFile(path) as zf, ZipIndex(path) as zi:
        names = zf.namelist()
        assert len(names) == 65_600 and zi.namelist() == names
        for name in names[::997] + names[-3:]:
            assert zi.read(name) == zf.read(name)


def test_the_zip64_extra_field():
    """Sizes and offset stored as 0xFFFFFFFF come from the zip64 extra field, in order."""
    other = struct.pack("<HH", 0x5455, 5) + b"12345"  # a timestamp field first
    z64 = struct.pack("<HHQQQ", 0x0001, 24, 5_000_000_000, 4_900_000_000, 7_000_000_000)
    got = _zip64_extra(other + z64, 0xFFFFFFFF, 0xFFFFFFFF, 0xFFFFFFFF)
    assert got == (5_000_000_000, 4_900_000_000, 7_000_000_000)
    only_offset = struct.pack("<HHQ", 0x0001, 8, 7_000_000_000)
    assert _zip64_extra(only_offset, 10, 9, 0xFFFFFFFF) == (10, 9, 7_000_000_000)
    with pytest.raises(ZipNotUnderstood):
        _zip64_extra(other, 0xFFFFFFFF, 1, 2)


def _copy(path: Path) -> bytearray:
    return bytearray(path.read_bytes())


def test_a_damaged_member_is_caught(tmp_path):
    """A byte changed in a member's data: the CRC check fails, as zipfile's does."""
    src = DATA / "fmt-jpk-fd_spot3-0192.jpk-force"
    with zipfile.ZipFile(src) as zf:
        info = max(zf.infolist(), key=lambda i: i.compress_size)
        start = info.header_offset + 30 + len(info.filename.encode()) + len(info.extra)
    raw = _copy(src)
    raw[start + info.compress_size // 2] ^= 0xFF
    bad = tmp_path / "bad.jpk-force"
    bad.write_bytes(bytes(raw))
    with zipfile.ZipFile(bad) as zf, pytest.raises(zipfile.BadZipFile):
        zf.read(info.filename)
    with ZipIndex(bad) as zi, pytest.raises(ZipNotUnderstood):
        zi.read(info.filename)


def test_unusual_archives_are_declined_and_zipfile_reads_them(tmp_path):
    """Data before the archive (zipfile reads it) and a member marked encrypted: declined by
    ZipIndex; the JPK reader opens the first through zipfile and reads the same curves."""
    src = DATA / "fmt-jpk-fd_spot3-0192.jpk-force"
    pre = tmp_path / "prefixed.jpk-force"
    pre.write_bytes(b"\0" * 100 + src.read_bytes())
    with pytest.raises(ZipNotUnderstood):
        ZipIndex(pre)
    archive = jpk._JPKArchive(pre)
    try:
        assert isinstance(archive.zip, zipfile.ZipFile)
        reference = jpk._JPKArchive(src)
        try:
            a, b = archive.curve(0), reference.curve(0)
            assert a["metadata"]["spring constant"] == b["metadata"]["spring constant"]
            for column, values in b["data"].items():
                assert (a["data"][column] == values).all()
        finally:
            reference.close()
    finally:
        archive.close()
    raw = _copy(src)
    at = raw.find(struct.pack("<I", 0x02014B50))  # the first central directory entry
    raw[at + 8] |= 0x1  # its general-purpose flags: encrypted
    enc = tmp_path / "encrypted.jpk-force"
    enc.write_bytes(bytes(raw))
    with pytest.raises(ZipNotUnderstood):
        ZipIndex(enc)


def test_threads_read_one_archive(tmp_path):
    """Members read from four threads at once are the members (one file position, locked)."""
    src = DATA / "fmt-jpk-fd_map2x2_extracted.jpk-force-map"
    with zipfile.ZipFile(src) as zf:
        want = {n: zf.read(n) for n in zf.namelist()}
    errors = []
    with ZipIndex(src) as zi:
        def work():
            try:
                for _ in range(3):
                    for name, data in want.items():
                        assert zi.read(name) == data
            except AssertionError as exc:  # pragma: no cover - reported below
                errors.append(exc)

        threads = [threading.Thread(target=work) for _ in range(4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert not errors
