"""Print the README's two set-up commands, one per line, as .ci/run runs them.

They are the first two ```bash blocks of the section headed "## Set-up"; each block holds
one command (a line ending in a backslash continues it).
"""

import re
import sys


def setup_commands(readme: str) -> list[str]:
    section = readme.split("\n## Set-up", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```bash\n(.*?)```", section, flags=re.DOTALL)[:2]
    return [" ".join(block.replace("\\\n", " ").split()) for block in blocks]


if __name__ == "__main__":
    with open(sys.argv[1], encoding="utf-8") as f:
        print("\n".join(setup_commands(f.read())))
