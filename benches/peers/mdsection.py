"""Write a benchmark's Markdown into a document between markers.

Every benchmark script that publishes a table calls `write_section(path,
name, body)`: the text between `<!-- BEGIN name -->` and `<!-- END name -->`
in `path` is replaced by `body` (the markers are appended at the end when
the document does not have them yet). The rest of the document is left
alone, so several scripts can share one page without overwriting each
other, and a table in the docs is always the one its script last printed.

`header(command)` is the line every section opens with: the machine (CPU
model and core count), the date and the command that produced it.
"""

import datetime
import os
import platform
import re


def machine():
    """The CPU model and the number of cores, as /proc/cpuinfo gives them."""
    model, cores = platform.processor() or platform.machine(), os.cpu_count()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{model}, {cores} cores"


def header(command):
    """`Measured on <machine>, <date>, by `<command>`.`"""
    date = datetime.date.today().isoformat()
    return f"Measured on {machine()}, {date}, by `{command}`."


def write_section(path, name, body):
    """Replaces the section `name` of the Markdown file `path` by `body`."""
    begin, end = f"<!-- BEGIN {name} -->", f"<!-- END {name} -->"
    text = open(path).read() if os.path.exists(path) else ""
    block = f"{begin}\n{body.strip()}\n{end}"
    pattern = re.compile(re.escape(begin) + r".*?" + re.escape(end), re.S)
    if pattern.search(text):
        text = pattern.sub(lambda _: block, text, count=1)
    else:
        text = text.rstrip() + ("\n\n" if text else "") + block + "\n"
    with open(path, "w") as f:
        f.write(text)
