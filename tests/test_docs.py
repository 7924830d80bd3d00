"""The README's parameter table is the one `lemsoccer params` prints from core/params.py."""
from pathlib import Path

from core.params import parameter_table

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_lists_every_parameter_with_its_value_and_source():
    text = README.read_text()
    rows = parameter_table()
    assert len(rows) > 30
    for name, value, source in rows:
        line = next((ln for ln in text.splitlines() if ln.startswith(f"| `{name}` |")), None)
        assert line is not None, f"README has no row for {name}"
        shown = f"{value:.6g}" if isinstance(value, float) else str(value)
        assert line.startswith(f"| `{name}` | {shown} |"), f"README shows another value for {name}: {line}"
        assert source in line, f"README's row for {name} has an old source text"
