"""The core never imports the shell: click and rich stay out of sys.modules."""

import subprocess
import sys

CORE = [
    "ripcli.demonstration", "ripcli.frames", "ripcli.segmentation", "ripcli.model", "ripcli.gmm", "ripcli.rips",
    "ripcli.stylus", "ripcli.scenarios", "ripcli.pipeline", "ripcli.reproduction", "ripcli.recognition",
    "ripcli.obstacles",
]


def test_core_imports_no_click_or_rich() -> None:
    code = (
        "import sys, importlib\n"
        f"for name in {CORE!r}:\n"
        "    importlib.import_module(name)\n"
        "print(','.join(sorted(m for m in ('click', 'rich') if m in sys.modules)))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert result.stdout.strip() == ""
