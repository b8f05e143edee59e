"""The scan cache of file-based motion sources: what is rescanned, and what a scan gives."""
import os

from synth.motion.scan_cache import scan_files, sequences_of
from synth.motion.source import SequenceInfo


def _scan_one(job):
    """A file of digits is a sequence of that many frames; anything else is unusable."""
    root, rel = job
    text = open(os.path.join(root, rel)).read()
    return (rel, {"num_frames": int(text)}, None) if text.isdigit() else (rel, None, f"not a number: {text!r}")


def _scan(root, cache, key=None, workers=1):
    logged = []
    files = sorted(os.listdir(root))
    entries = scan_files(str(root), files, _scan_one, lambda f: (str(root), f), str(cache), key=key,
                         workers=workers, min_parallel=1, log=logged.append, label="test")
    return entries, logged


def _tree(tmp_path):
    root = tmp_path / "files"
    root.mkdir()
    for i, text in enumerate(["12", "7", "bad", "30"]):
        (root / f"f{i}.txt").write_text(text)
    return root


def test_cache_reused_then_only_changed_files_rescanned(tmp_path):
    root, cache = _tree(tmp_path), tmp_path / "scan.json"
    first, logged = _scan(root, cache)
    assert [e["info"] and e["info"]["num_frames"] for e in first.values()] == [12, 7, None, 30]
    assert first["f2.txt"]["reason"] == "not a number: 'bad'" and logged == ["checking 4 test file(s) under "
                                                                              f"{root} (0 cached)"]
    again, logged = _scan(root, cache)
    assert again == first and logged == []
    (root / "f1.txt").write_text("70")  # another size: rescanned, the rest from the cache
    changed, logged = _scan(root, cache)
    assert changed["f1.txt"]["info"] == {"num_frames": 70} and logged[0].endswith("(3 cached)")


def test_another_key_or_a_damaged_cache_rescans_everything(tmp_path):
    root, cache = _tree(tmp_path), tmp_path / "scan.json"
    first, _ = _scan(root, cache, key="a")
    _, logged = _scan(root, cache, key="b")
    assert logged[0].endswith("(0 cached)")
    cache.write_text("{not json")
    entries, logged = _scan(root, cache, key="b")
    assert logged[0].endswith("(0 cached)") and entries == first


def test_workers_give_the_same_entries_and_sequences(tmp_path):
    root = _tree(tmp_path)
    one, _ = _scan(root, tmp_path / "one.json")
    two, _ = _scan(root, tmp_path / "two.json", workers=2)
    assert two == one
    seqs, skipped = sequences_of(two, lambda rel, i: SequenceInfo(rel, i["num_frames"], 30.0, "neutral"))
    assert [(s.name, s.num_frames) for s in seqs] == [("f0.txt", 12), ("f1.txt", 7), ("f3.txt", 30)]
    assert [(s.path, s.reason) for s in skipped] == [("f2.txt", "not a number: 'bad'")]
