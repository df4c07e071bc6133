# SCons build script of the offline AVR platform (stands in for platformio/atmelavr's builder).
# Toolchain: Debian's gcc-avr 5.4 / avr-libc / avrdude on PATH. Flags follow the Arduino IDE's
# platform.txt for the Yún (-Os, section GC, LTO), so the ELF matches what the IDE would build.
import os
import sys
import time
from os.path import join

from SCons.Script import (AlwaysBuild, Builder, COMMAND_LINE_TARGETS, Default,
                          DefaultEnvironment)

env = DefaultEnvironment()
board = env.BoardConfig()

env.Replace(
    AR="avr-gcc-ar", AS="avr-gcc", CC="avr-gcc", CXX="avr-g++", GDB="avr-gdb",
    OBJCOPY="avr-objcopy", RANLIB="avr-gcc-ranlib", SIZETOOL="avr-size",
    ARFLAGS=["rc"],
    PROGNAME="firmware",
    PROGSUFFIX=".elf",
    # checkprogsize: flash = .text + .data, RAM = .data + .bss + .noinit (avr-size -A sections)
    SIZEPROGREGEXP=r"^(?:\.text|\.data|\.bootloader)\s+(\d+).*",
    SIZEDATAREGEXP=r"^(?:\.data|\.bss|\.noinit)\s+(\d+).*",
    SIZECHECKCMD="$SIZETOOL -A -d $SOURCES",
    SIZEPRINTCMD="$SIZETOOL -A -d $SOURCES",
    UPLOADER="avrdude",
)

mcu = board.get("build.mcu")
env.Append(
    ASFLAGS=["-x", "assembler-with-cpp", "-flto", "-mmcu=" + mcu],
    CCFLAGS=["-Os", "-g", "-mmcu=" + mcu, "-ffunction-sections", "-fdata-sections", "-flto", "-MMD"],
    CFLAGS=["-std=gnu11", "-fno-fat-lto-objects"],
    CXXFLAGS=["-std=gnu++11", "-fno-exceptions", "-fno-threadsafe-statics", "-fpermissive",
              "-Wno-error=narrowing"],
    CPPDEFINES=[("F_CPU", "$BOARD_F_CPU")],
    LINKFLAGS=["-Os", "-g", "-mmcu=" + mcu, "-flto", "-fuse-linker-plugin", "-Wl,--gc-sections"],
    LIBS=["m"],
    BUILDERS=dict(
        ElfToHex=Builder(
            action=env.VerboseAction("$OBJCOPY -O ihex -R .eeprom $SOURCES $TARGET", "Building $TARGET"),
            suffix=".hex"),
        ElfToEep=Builder(
            action=env.VerboseAction(
                "$OBJCOPY -O ihex -j .eeprom --set-section-flags=.eeprom=alloc,load "
                "--no-change-warnings --change-section-lma .eeprom=0 $SOURCES $TARGET",
                "Building $TARGET"),
            suffix=".eep"),
    ),
)

# The map file: tools/firmware_size.py reads it for the bytes per module (make build's report).
env.Append(LINKFLAGS=["-Wl,-Map,${BUILD_DIR}/${PROGNAME}.map"])

# Options for the LTO link only, from platformio.ini (custom_link_flags): code is generated there.
env.Append(LINKFLAGS=env.GetProjectOption("custom_link_flags", "").split())


# The order of the code sections in flash (platformio.ini: custom_link_order, a file of section names written by
# tools/link_order.py): the linker's own script with those sections placed first, in that order, where it
# places .text.* (every other section follows as before). Callers then lie within rcall/rjmp reach of their
# targets, which --relax needs to shorten a call or jmp (docs/firmware.md).
def _ordered_script(order_file):
    import subprocess
    out = subprocess.run(["avr-ld", "-m" + board.get("build.ldemulation", "avr5"), "-n", "--verbose"],
                         check=True, capture_output=True, text=True).stdout
    script = out.split("=" * 50)[1].split("\n", 1)[1].rsplit("\n", 1)[0]
    names = [n.strip() for n in open(order_file).read().splitlines() if n.strip() and not n.startswith("#")]
    listed = "".join("    *(.text.%s)\n    *(.text.%s.*)\n" % (n, n) for n in names)
    anchor = "     *(.text.*)\n"
    if script.count(anchor) != 1:
        sys.stderr.write("link order: the linker's script has no single '*(.text.*)' line; order not applied\n")
        return None
    path = join(env.subst("$BUILD_DIR"), "link_order.ld")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        f.write(script.replace(anchor, listed + anchor))
    return path


_order = env.GetProjectOption("custom_link_order", "")
if _order:
    _order = join(env.subst("$PROJECT_DIR"), _order)
    env.Depends(join("$BUILD_DIR", "${PROGNAME}.elf"), _order)
    _script = _ordered_script(_order)
    if _script:
        env.Append(LINKFLAGS=["-Wl,-T," + _script])

if "nobuild" in COMMAND_LINE_TARGETS:
    target_elf = join("$BUILD_DIR", "${PROGNAME}.elf")
    target_hex = join("$BUILD_DIR", "${PROGNAME}.hex")
else:
    target_elf = env.BuildProgram()
    target_hex = env.ElfToHex(join("$BUILD_DIR", "${PROGNAME}"), target_elf)
    env.ElfToEep(join("$BUILD_DIR", "${PROGNAME}"), target_elf)
    env.Depends(target_hex, "checkprogsize")

AlwaysBuild(env.Alias("nobuild", target_hex))
target_buildprog = env.Alias("buildprog", target_hex, target_hex)

target_size = env.Alias("size", target_elf, env.VerboseAction("$SIZEPRINTCMD", "Calculating size $SOURCE"))
AlwaysBuild(target_size)

# Upload: the Yún's Caterina bootloader (avr109) is entered by opening the USB port at 1200 baud.
env.Replace(
    UPLOADERFLAGS=["-p", mcu, "-c", board.get("upload.protocol", "avr109"), "-P", '"$UPLOAD_PORT"',
                   "-b", "$UPLOAD_SPEED", "-D"],
    UPLOADCMD="$UPLOADER $UPLOADERFLAGS -U flash:w:$SOURCES:i",
    UPLOAD_SPEED=board.get("upload.speed", 57600),
)


def wait_for_bootloader_port(port, before, timeout=5.0):
    """The port Caterina comes up on after the touch: a new one (the 32U4 re-enumerates), else the given one while
    it exists (a port that enumeration does not list, e.g. the twin's pty: `crawler twin --usb`)."""
    from platformio.device.list.util import list_serial_ports
    print("Waiting for the bootloader's port...")
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        new = [p["port"] for p in list_serial_ports() if p["port"] not in before]
        if new:
            return new[0]
        if port not in before and os.path.exists(port):
            return port
        time.sleep(0.25)
    if os.path.exists(port):
        return port
    sys.stderr.write("Error: no bootloader port after the 1200-baud touch on %s\n" % port)
    env.Exit(1)


def before_upload(target, source, env):  # pylint: disable=unused-argument
    from platformio.device.list.util import list_serial_ports
    env.AutodetectUploadPort()
    before = [p["port"] for p in list_serial_ports()]
    env.TouchSerialPort("$UPLOAD_PORT", 1200)
    if board.get("upload.wait_for_upload_port", False):
        env.Replace(UPLOAD_PORT=wait_for_bootloader_port(env.subst("$UPLOAD_PORT"), before))


upload = env.Alias("upload", target_hex, [env.VerboseAction(before_upload, "Looking for upload port..."),
                                          env.VerboseAction("$UPLOADCMD", "Uploading $SOURCE")])
AlwaysBuild(upload)

Default([target_buildprog, target_size])
