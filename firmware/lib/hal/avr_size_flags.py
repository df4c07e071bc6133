# Adds -mcall-prologues when building for the AVR: prologues/epilogues become shared subroutines
# (about 300 B less flash; ISRs keep their own). With -flto the option travels with this library's
# objects into the whole-program link, so it applies to the firmware as a whole.
# NOTE: better placed in platformio.ini's build_flags for the AVR envs; this keeps it within firmware/.
Import("env")

if env.get("PIOPLATFORM") != "native-gtest" and "avr" in env.subst("$CC"):
    env.Append(CCFLAGS=["-mcall-prologues"])
