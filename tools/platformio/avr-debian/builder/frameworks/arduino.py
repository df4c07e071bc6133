# The Arduino framework from Debian's arduino-core-avr (1.8.7): stands in for PlatformIO's
# framework-arduino-avr package. The core is compiled with -w like the Arduino IDE's default;
# WString.cpp is left out (it does not compile with avr-gcc 5.4, and the firmware uses no String).
from os.path import isdir, join

from SCons.Script import DefaultEnvironment

env = DefaultEnvironment()
board = env.BoardConfig()

FRAMEWORK_DIR = env.GetProjectOption("custom_arduino_dir", "/usr/share/arduino/hardware/arduino/avr")
core_dir = join(FRAMEWORK_DIR, "cores", board.get("build.core", "arduino"))
variant_dir = join(FRAMEWORK_DIR, "variants", board.get("build.variant"))
if not isdir(core_dir):
    env.Exit("Arduino core not found at %s: install Debian's arduino-core-avr (tools/bootstrap)" % core_dir)

env.Append(
    CPPDEFINES=[
        ("ARDUINO", 10807), "ARDUINO_ARCH_AVR",
        ("USB_VID", board.get("build.vid")), ("USB_PID", board.get("build.pid")),
        ("USB_MANUFACTURER", '\\"%s\\"' % board.get("build.usb_manufacturer", "Unknown")),
        ("USB_PRODUCT", '\\"%s\\"' % board.get("build.usb_product")),
    ],
    CPPPATH=[core_dir, variant_dir],
)
env.Append(CCFLAGS=board.get("build.extra_flags", "").split())

quiet = env.Clone()
quiet.Append(CCFLAGS=["-w"])
env.Prepend(LIBS=[quiet.BuildLibrary(join("$BUILD_DIR", "FrameworkArduino"), core_dir,
                                     src_filter="+<*> -<WString.cpp>")])
