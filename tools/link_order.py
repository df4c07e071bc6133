#!/usr/bin/env python3
"""The order of the firmware's code sections in flash, so that calls and jumps reach their targets short.

    tools/link_order.py [ELF] [--write] [--check] [--seed N] [--rounds N]

On the ATmega32U4 `rcall`/`rjmp` (2 B) reach +-4 KB, `call`/`jmp` (4 B) anywhere; the linker's --relax turns
a long one short only where the target lies in reach. Which targets do depends on where each function lands.
The LTO link emits one section per function (`-ffunction-sections` at the link, platformio.ini); the offline
platform's builder places the sections named in firmware/link_order.txt first, in that order, and every other
one after them as the linker would (tools/platformio/avr-debian/builder/main.py).

This tool reads the built ELF and its map: each code section's size and the calls and jumps between sections
(avr-objdump -d), then searches an order (seeded random moves, kept when no more calls are out of reach,
preferring shorter total distance) and prints how many calls and jumps lie beyond 4 KB in the current and in
the found order. --write stores the found order in firmware/link_order.txt. A stale file is harmless: names
that no longer exist match nothing, new sections go after the listed ones; `make build` shows the size.
--check (the build suite runs it after the build) exits with status 1 when a short search from the ELF's order
finds one with fewer calls and jumps beyond reach: then firmware/link_order.txt is stale (rerun with --write,
build again, and commit the file with the change that made it stale).
"""
import argparse
import random
import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
DEFAULT_ELF = ROOT / ".pio" / "build" / "yun_debian" / "firmware.elf"
ORDER_FILE = ROOT / "firmware" / "link_order.txt"
REACH = 4000  # bytes: rcall/rjmp reach +-2K words from the next instruction; a margin for what moves


def sections(map_file):
    """Code input sections of .text.* from the map, in placement order: (name, address, size).

    Sections of one name from several objects (libgcc's prologue and epilogue are both .text.libgcc.prologue, the
    avr-libc pieces all .text.avr-libc) go wherever the first `*(.text.NAME)` of the script puts them, together:
    they are one block here, from the first one's address to the last one's end (the linker keeps them adjacent).
    """
    found, pending = [], None
    text = map_file.read_text()
    text = text[text.find("Linker script and memory map"):]  # NOTE: not the discarded sections listed before it
    for line in text.splitlines():
        m = re.match(r"^ (\.text\.\S+)\s*$", line)
        if m:
            pending = m.group(1)
            continue
        m = re.match(r"^ (\.text\.\S+)?\s+0x([0-9a-f]+)\s+0x([0-9a-f]+)\s+(\S+)", line)
        if m and (m.group(1) or pending):
            name, addr, size = m.group(1) or pending, int(m.group(2), 16), int(m.group(3), 16)
            if size:
                found.append((name[len(".text."):], addr, size))
        pending = None
    blocks = {}
    for name, addr, size in found:
        if name in blocks:
            start, end = blocks[name]
            blocks[name] = (min(start, addr), max(end, addr + size))
        else:
            blocks[name] = (addr, addr + size)
    return sorted(((n, a, e - a) for n, (a, e) in blocks.items()), key=lambda t: t[1])


def branches(elf):
    """(from address, to address, long) of every call, rcall, jmp and rjmp in the ELF (long: call or jmp, 4 B)."""
    out = subprocess.run(["avr-objdump", "-d", str(elf)], check=True, capture_output=True, text=True).stdout
    for m in re.finditer(r"^\s+([0-9a-f]+):\t(?:[0-9a-f]{2} )+\s*\t(r?call|r?jmp)\t[^;\n]*;\s*0x([0-9a-f]+)", out, re.M):
        yield int(m.group(1), 16), int(m.group(3), 16), not m.group(2).startswith("r")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("elf", nargs="?", default=str(DEFAULT_ELF))
    ap.add_argument("--write", action="store_true", help=f"store the order in {ORDER_FILE.relative_to(ROOT)}")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--rounds", type=int, default=None, help="search steps (default 40000, with --check 3000)")
    ap.add_argument("--check", action="store_true",
                    help="exit 1 when the search finds fewer calls and jumps beyond reach than the ELF has")
    args = ap.parse_args(argv)
    rounds = args.rounds if args.rounds is not None else 3000 if args.check else 40000
    elf = Path(args.elf)
    secs = sections(elf.with_suffix(".map"))
    if not secs:
        sys.exit(f"{elf.with_suffix('.map')}: no .text.* sections (is -ffunction-sections at the link?)")
    start = min(a for _, a, _ in secs)
    size = {n: s for n, _, s in secs}

    def owner(addr):
        for n, a, s in secs:
            if a <= addr < a + s:
                return n, addr - a
        return None, 0  # NOTE: the vector table: its slots stay 4 B whether the linker relaxes their jumps or not

    edges = []  # (section, offset of the branch in it, target section, offset of the target in it)
    long_now = 0  # calls and jumps between code sections that the linker left long in this ELF
    for src, dst, is_long in branches(elf):
        (a, oa), (b, ob) = owner(src), owner(dst)
        if a and b and a != b:
            edges.append((a, oa, b, ob))
            long_now += is_long

    def cost(order):
        pos, p = {}, start
        for n in order:
            pos[n] = p
            p += size[n]
        far = dist = 0
        for a, oa, b, ob in edges:
            d = abs(pos[b] + ob - pos[a] - oa)
            far += d > REACH
            dist += d
        return far, dist

    names = [n for n, _, _ in secs]
    best, best_cost = names[:], cost(names)
    print(f"{len(names)} code sections, {len(edges)} calls/jumps between them; beyond reach now: {best_cost[0]}")
    rng = random.Random(args.seed)
    for _ in range(rounds):
        order = best[:]
        i, j = rng.randrange(len(order)), rng.randrange(len(order))
        order.insert(j, order.pop(i))
        c = cost(order)
        if c <= best_cost:
            best, best_cost = order, c
    print(f"beyond reach in the found order: {best_cost[0]}")
    if args.check:
        # NOTE: the search's reach keeps a margin (REACH), so it may count a call as far that the linker made
        # short: stale only when it finds fewer far ones than the ELF really has.
        print(f"long calls/jumps between code sections in the ELF: {long_now}")
        if best_cost[0] < long_now:
            print(f"link order: stale, {long_now - best_cost[0]} call(s)/jump(s) could be short (2 B each): run "
                  f"tools/link_order.py --write, then build again")
            sys.exit(1)
    if args.write:
        ORDER_FILE.write_text(
            "# Code sections (.text.<name>) in the order they go into flash: generated by tools/link_order.py\n"
            "# from a built ELF (calls within rcall/rjmp reach); read by the offline platform's builder.\n"
            + "".join(n + "\n" for n in best))
        print(f"wrote {ORDER_FILE.relative_to(ROOT)}")


if __name__ == "__main__":
    main()
