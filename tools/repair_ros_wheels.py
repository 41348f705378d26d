"""Rewrite include paths that the ROS wheels' CMake exports hard-code from their build machine.

The `*__rosidl_generator_pyExport.cmake` files name `/opt/python/cp311-cp311/include/python3.11`
and that machine's numpy include directory; CMake refuses imported targets whose include
directories do not exist, so any package generating Python interfaces fails to configure.
Idempotent: files already pointing at this venv are left alone.
"""

import re
import sys
import sysconfig
from pathlib import Path

import numpy

BUILD_PREFIX = re.compile(
    r"/opt/python/cp311-cp311/(include/python3\.11|lib/python3\.11/site-packages/numpy/_core/include)"
)


def main() -> int:
    prefix = Path(sys.prefix)
    replacements = {
        "include/python3.11": sysconfig.get_paths()["include"],
        "lib/python3.11/site-packages/numpy/_core/include": numpy.get_include(),
    }
    fixed = 0
    for path in prefix.glob("share/*/cmake/*.cmake"):
        text = path.read_text()
        new = BUILD_PREFIX.sub(lambda m: replacements[m.group(1)], text)
        if new != text:
            path.write_text(new)
            fixed += 1
    print(f"repair_ros_wheels: rewrote {fixed} CMake export file(s) under {prefix}/share")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
