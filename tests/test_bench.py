"""Benchmarks' provenance: the sources digest and the header lines every GPU bench prints first."""


def test_the_bench_sources_digest_names_the_files_and_their_contents(tmp_path):
    """bench.sim's provenance line: the same files give the same digest; an edit or a rename changes it."""
    from tvenet_jax.bench.provenance import sources_digest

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


def test_every_gpu_bench_prints_the_code_it_measured():
    """bench.sim, bench.train and the gradient A/Bs start with the same provenance lines, whose `code:` line names
    the sources' digest (the device machines' copied checkouts have stale git metadata)."""
    from tvenet_jax.bench import provenance

    text = provenance.header("tvenet_jax.bench.train", ["--envs", "16"])
    keys = [line.split(":", 1)[0] for line in text.splitlines()]
    assert keys == ["date", "command", "code", "devices", "host CPU", "versions"]
    assert "command: python -m tvenet_jax.bench.train --envs 16" in text
    assert f"sources {provenance.sources_digest()}" in text and "flax " in text
