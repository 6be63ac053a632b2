"""The README's "From Python" example runs as it is written, in a copy of the example
campus, and the picture it saves opens with Pillow."""

import os
import re
import subprocess
import sys

from PIL import Image

from conftest import CAMPUS, ROOT


def test_the_readme_example_runs(tmp_path):
    text = (ROOT / "README.md").read_text()
    section = text.split("## From Python", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert len(code.strip().splitlines()) <= 17
    (tmp_path / "examples").mkdir()
    os.symlink(CAMPUS, tmp_path / "examples" / "campus")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True, text=True,
                         env={**os.environ, "MPLBACKEND": "Agg"})
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "78 answers"
    img = Image.open(tmp_path / "campus_route.png")
    assert img.size[0] > 300 and img.size[1] > 200
