"""What the bad-input tests ask of the CLI's stderr: one line, `tanview: KIND: ...`, naming the
problem (each of `words` in it), and no traceback. Shared by the new-user rounds' tests."""


def one_line(stderr: str, kind: str, *words: str) -> str:
    lines = stderr.splitlines()
    assert "Traceback" not in stderr
    assert len(lines) == 1, stderr
    assert lines[0].startswith(f"tanview: {kind}: "), stderr
    for w in words:
        assert w in lines[0], f"{w!r} not in {lines[0]!r}"
    return lines[0]
