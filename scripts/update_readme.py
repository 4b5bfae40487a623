"""Copy the generated comparison (docs/compare/compare.md) into README.md between its markers.

Run after ``puma-bench compare --out docs/compare``:  python scripts/update_readme.py
The README's comparison section is then exactly what the command produced
(tests/test_readme.py checks that they agree).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- compare:begin (scripts/update_readme.py) -->", "<!-- compare:end -->"


def generated_block(root: Path = ROOT) -> str:
    """The README block: compare.md without its title, headings demoted one level, plus the training curves."""
    text = (root / "docs" / "compare" / "compare.md").read_text()
    lines = text.splitlines()[1:]  # drop "# Classical vs learned policies"
    body = "\n".join(("#" + line) if line.startswith("## ") else line for line in lines).strip()
    curves = sorted((root / "models").glob("*/training_curve.png"))
    figures = [
        "![robustness curves](docs/compare/robustness_curves.png)",
        "",
        "![tracking error](docs/compare/tracking_error.png)",
    ]
    training = ["### Training curves", ""] + [f"![{p.parent.name}]({p.relative_to(root).as_posix()})" for p in curves]
    return "\n".join([body, "", *figures, "", *training])


def main() -> int:
    readme = ROOT / "README.md"
    text = readme.read_text()
    if BEGIN not in text or END not in text:
        print(f"README.md lacks the markers {BEGIN} ... {END}", file=sys.stderr)
        return 1
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    readme.write_text(f"{head}{BEGIN}\n{generated_block()}\n{END}{tail}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
