"""Print one of the README quick-start commands: ``run`` (the first) or ``test`` (the second).

The quick start is the fenced ``sh`` block under the "Quick start" heading;
it holds exactly two commands. CI runs the test command from here, and a test
checks the block, so README and CI cannot disagree.
"""

import re
import sys
from pathlib import Path


def quick_start_commands(readme: str) -> list[str]:
    section = readme.split("## Quick start", 1)[1]
    block = re.search(r"```(?:sh|bash|console)\n(.*?)```", section, re.S).group(1)
    return [line.strip() for line in block.splitlines() if line.strip() and not line.strip().startswith("#")]


if __name__ == "__main__":
    cmds = quick_start_commands((Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8"))
    which = sys.argv[1] if len(sys.argv) > 1 else "test"
    print(cmds[0] if which == "run" else cmds[1])
