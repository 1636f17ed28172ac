"""Output paths are refused before any work starts (one line, exit 2, nothing written)."""
import pytest

from harness.cli import main
from harness.errors import UsageError
from harness.outputs import check_output_dir, check_output_file

from conftest import PAPER


def test_checks(tmp_path):
    f = tmp_path / "file"
    f.write_text("x")
    assert check_output_dir(tmp_path / "new" / "dir", "--out") == tmp_path / "new" / "dir"
    with pytest.raises(UsageError, match="exists and is not a directory"):
        check_output_dir(f, "--out")
    with pytest.raises(UsageError, match="is a file, not a directory"):
        check_output_dir(f / "sub", "--out")
    with pytest.raises(UsageError, match="is a directory"):
        check_output_file(tmp_path, "-o")
    with pytest.raises(UsageError, match="is a file, not a directory"):
        check_output_file(f / "x.html", "-o")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if not (ro / "probe").parent.stat().st_mode & 0o200:
            import os
            if os.geteuid() != 0:  # root writes anywhere
                with pytest.raises(UsageError, match="not writable"):
                    check_output_dir(ro / "out", "--out")
    finally:
        ro.chmod(0o700)


@pytest.mark.parametrize("argv", [["run", str(PAPER), "--engines", "reference"],
                                  ["sweep", str(PAPER), "--param", "modules.mass=0.1,0.2"]])
def test_commands_refuse_an_output_under_a_file(tmp_path, capsys, argv):
    f = tmp_path / "file"
    f.write_text("x")
    assert main(argv + ["--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --out") and "exists and is not a directory" in err and err.count("\n") == 1
    assert main(argv + ["--out", str(f / "sub")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]
