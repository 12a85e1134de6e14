"""Benchmarks' provenance: bench.sim's sources digest."""


def test_the_bench_sources_digest_names_the_files_and_their_contents(tmp_path):
    """bench.sim's provenance line: the same files give the same digest; an edit or a rename changes it."""
    from tvenet_jax.bench.sim import sources_digest

    (tmp_path / "sub").mkdir()
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    (tmp_path / "notes.txt").write_text("not a source")
    first = sources_digest(tmp_path)
    assert len(first) == 12 and first == sources_digest(tmp_path)
    (tmp_path / "notes.txt").write_text("still not a source")
    assert sources_digest(tmp_path) == first
    (tmp_path / "a.py").write_text("x = 2\n")
    edited = sources_digest(tmp_path)
    assert edited != first
    (tmp_path / "sub" / "b.py").rename(tmp_path / "sub" / "c.py")
    assert sources_digest(tmp_path) != edited
