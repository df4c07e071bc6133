#!/usr/bin/env python3
"""`make demo` until the demo pipeline lands: says honestly what has been built so far."""
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
print("demo: the firmware is built (.pio/build/yun_debian/firmware.elf):")
subprocess.run([sys.executable, str(ROOT / "tools" / "firmware_size.py")], check=True)
print("demo: the digital twin, the REST walk and FastSLAM are not part of this build yet; "
      "nothing else was run.")
