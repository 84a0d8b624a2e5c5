"""Named FMUs (``fmu = "wmr"``): built into this user's cache, loaded only when intact.

A named FMU is never taken from the folder a command runs in, a cached file whose content
differs from the hash recorded when it was built is rebuilt before it is loaded, and a
cache folder that others may write into is refused.
"""

from __future__ import annotations

import json
import os
import zipfile

import pytest
from wmr_cosim.hosting.fmi import builtins
from wmr_cosim.hosting.userfiles import CacheError, cache_root


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh cache of this test's own."""
    root = tmp_path / "cache"
    monkeypatch.setenv("WMR_COSIM_CACHE", str(root))
    return root


def test_the_registry_names_the_plants():
    assert {"wmr", "wmr3", "unicycle"} <= set(builtins.names())
    assert builtins.is_builtin(" WMR ") and not builtins.is_builtin("wmr.fmu")


def test_a_named_fmu_is_built_into_the_cache_with_its_hash(cache, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    path = builtins.builtin_fmu("wmr")
    assert path.is_relative_to(cache) and path.name == "WMR.fmu"
    record = json.loads((path.parent / builtins.RECORD).read_text())
    assert record["file"] == "WMR.fmu" and record["sha256"] == builtins._sha256(path)
    umask = os.umask(0o022)
    os.umask(umask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask  # readable as other files are
    assert not (tmp_path / "build").exists()
    assert builtins.builtin_fmu("WMR") == path  # found again, not rebuilt
    assert path.stat().st_mtime_ns == builtins.builtin_fmu("wmr").stat().st_mtime_ns


def test_a_planted_fmu_in_the_working_folder_is_never_loaded(cache, tmp_path, monkeypatch):
    """A ./build/fmus/WMR.fmu newer than the sources (as a fresh clone makes it) was loaded
    before; now the name resolves to the cache whatever the working folder holds."""
    monkeypatch.chdir(tmp_path)
    planted = tmp_path / "build" / "fmus" / "WMR.fmu"
    planted.parent.mkdir(parents=True)
    planted.write_bytes(b"not an FMU")
    path = builtins.resolve_fmu("wmr", tmp_path)
    assert path != planted and path.is_relative_to(cache)
    assert zipfile.is_zipfile(path)


def test_a_tampered_cached_fmu_is_rebuilt_before_it_is_loaded(cache):
    path = builtins.builtin_fmu("wmr")
    tampered = path.read_bytes()[:-10] + b"0123456789"  # e.g. a library swapped inside
    path.write_bytes(tampered)
    again = builtins.builtin_fmu("wmr")
    assert again.read_bytes() != tampered and zipfile.is_zipfile(again)
    record = json.loads((again.parent / builtins.RECORD).read_text())
    assert record["sha256"] == builtins._sha256(again)


def test_a_record_that_points_elsewhere_is_not_followed(cache, tmp_path):
    path = builtins.builtin_fmu("wmr")
    elsewhere = tmp_path / "evil.fmu"
    elsewhere.write_bytes(b"x")
    record = path.parent / builtins.RECORD
    record.write_text(json.dumps({"file": "../../../evil.fmu",
                                  "sha256": builtins._sha256(elsewhere)}))
    assert builtins.builtin_fmu("wmr") == path and zipfile.is_zipfile(path)


def test_a_cache_that_others_may_write_is_refused(cache):
    cache.mkdir(mode=0o700)
    os.chmod(cache, 0o777)
    with pytest.raises(CacheError, match="may be written by others"):
        cache_root()


def test_an_unknown_name_lists_the_registered_ones(cache):
    with pytest.raises(builtins.BuiltinError, match="registered names are .*wmr"):
        builtins.builtin_fmu("nope")
