#!/usr/bin/env python3
"""Flash and static RAM of the firmware ELF against the project's budgets.

    tools/firmware_size.py [ELF] [--json]

Flash = .text + .data (what the bootloader writes), static RAM = .data + .bss + .noinit, read with
avr-size -A. Exits 1 when a hard limit is exceeded (make test fails the build then).
"""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_ELF = ROOT / ".pio" / "build" / "yun_debian" / "firmware.elf"

# Budgets (firmware issue): the goal is what the stock Bridge library needs for a REST server that does
# nothing else; the hard limit is half of the Yún's sketch flash (28,672 B) and RAM (2,560 B).
BUDGETS = {
    "flash": {"goal": 10172, "limit": 14336, "capacity": 28672},
    "ram": {"goal": 1024, "limit": 1280, "capacity": 2560},
}


def measure(elf):
    out = subprocess.run(["avr-size", "-A", "-d", str(elf)], check=True, capture_output=True, text=True).stdout
    sections = {}
    for line in out.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[0].startswith(".") and parts[1].isdigit():
            sections[parts[0]] = int(parts[1])
    flash = sections.get(".text", 0) + sections.get(".data", 0)
    ram = sections.get(".data", 0) + sections.get(".bss", 0) + sections.get(".noinit", 0)
    return {"flash": flash, "ram": ram}


def report(sizes):
    rows = []
    for key, used in sizes.items():
        b = BUDGETS[key]
        rows.append(dict(what=key, bytes=used, goal=b["goal"], limit=b["limit"], capacity=b["capacity"],
                         within_goal=used <= b["goal"], within_limit=used <= b["limit"]))
    return rows


def main(argv):
    args = [a for a in argv if not a.startswith("--")]
    elf = Path(args[0]) if args else DEFAULT_ELF
    if not elf.exists():
        print(f"firmware_size: {elf} not found (build it with `make build`)", file=sys.stderr)
        return 2
    rows = report(measure(elf))
    if "--json" in argv:
        print(json.dumps(rows))
    else:
        for r in rows:
            verdict = "within goal" if r["within_goal"] else ("over goal" if r["within_limit"] else "OVER LIMIT")
            print(f"firmware {r['what']:5s}: {r['bytes']:6d} B  ({100 * r['bytes'] / r['capacity']:4.1f} % of "
                  f"{r['capacity']})  goal {r['goal']} B, limit {r['limit']} B: {verdict}")
    return 0 if all(r["within_limit"] for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
