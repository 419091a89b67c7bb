"""The FMUs' source hash is reused while the sources stay as they were, and computed (and checked) again as soon
as one changes (fmus.build.current_source_hash): a run of unchanged sources starts without hashing them."""
from __future__ import annotations

import os

import pytest

from fmus import build


@pytest.fixture
def sources(tmp_path, monkeypatch):
    """One shipped source file, and a count of the times the hash is computed from the sources."""
    source = tmp_path / "src" / "block.py"
    source.parent.mkdir()
    source.write_text("X = 1\n", encoding="utf-8")
    monkeypatch.setattr(build, "_source_files", lambda: [source])
    monkeypatch.setattr(build, "_ROOT", tmp_path)  # the hash names each file relative to the tree
    computed = []
    real = build.source_hash
    monkeypatch.setattr(build, "source_hash", lambda: computed.append(1) or real())
    return source, computed


def test_the_hash_is_reused_while_no_source_changes(sources, tmp_path):
    source, computed = sources
    first = build.current_source_hash(tmp_path / "fmus")
    assert build.current_source_hash(tmp_path / "fmus") == first
    assert len(computed) == 1
    assert (tmp_path / "fmus" / build.SOURCE_HASH_RECORD).is_file()


def test_a_changed_source_is_hashed_and_checked_again(sources, tmp_path):
    source, computed = sources
    first = build.current_source_hash(tmp_path / "fmus")
    source.write_text("X = 2\n", encoding="utf-8")
    stat = source.stat()
    os.utime(source, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))  # a later edit, also on coarse clocks
    second = build.current_source_hash(tmp_path / "fmus")
    assert second != first and len(computed) == 2
    source.write_text("X = (\n", encoding="utf-8")  # broken: the check that runs with the hash names it
    os.utime(source, ns=(stat.st_atime_ns, stat.st_mtime_ns + 2_000_000))
    with pytest.raises(build.BuildError, match="block.py"):
        build.current_source_hash(tmp_path / "fmus")


def test_an_unreadable_record_is_computed_again(sources, tmp_path):
    source, computed = sources
    first = build.current_source_hash(tmp_path / "fmus")
    (tmp_path / "fmus" / build.SOURCE_HASH_RECORD).write_text("{not json", encoding="utf-8")
    assert build.current_source_hash(tmp_path / "fmus") == first and len(computed) == 2
