"""The README's Python example, run verbatim (it is extracted from README.md)."""

import pathlib
import re

README = pathlib.Path(__file__).resolve().parents[2] / "README.md"


def test_readme_python_example_runs():
    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "README.md has no python example"
    code = blocks[0]
    assert len(code.strip().splitlines()) <= 5
    namespace = {}
    exec(compile(code, str(README), "exec"), namespace)
    assert 0.0 < namespace["iou"] <= 1.0


def test_readme_batch_example_runs(capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    batch = [b for b in blocks if "badet.batch" in b]
    assert batch, "README.md has no badet.batch example"
    namespace = {}
    exec(compile(batch[0], str(README), "exec"), namespace)
    assert [r["seed"] for r in namespace["runs"]] == [0, 1, 2, 3]
    assert len(capsys.readouterr().out.splitlines()) == 4


def test_readme_cpp_example_is_ten_lines():
    blocks = re.findall(r"```cpp\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks and len(blocks[0].strip().splitlines()) <= 10
