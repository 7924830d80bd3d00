"""`lemsoccer params`: the paper's parameters and our choices, with their sources."""
from __future__ import annotations


def register(sub) -> None:
    p = sub.add_parser("params", help="print every constant with its source (Markdown table)")
    p.set_defaults(func=run)


def run(args) -> int:
    from core.params import parameter_table

    print("| parameter | value | source |")
    print("|---|---|---|")
    for name, value, source in parameter_table():
        print(f"| `{name}` | {value:.6g} | {source} |" if isinstance(value, float) else f"| `{name}` | {value} | {source} |")
    return 0
