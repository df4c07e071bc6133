# SCons build script of the host platform: the system gcc/g++ with AddressSanitizer and
# UndefinedBehaviorSanitizer on, so every firmware module test runs under both.
import os

from SCons.Script import AlwaysBuild, Default, DefaultEnvironment

env = DefaultEnvironment()
SANITIZE = ["-fsanitize=address,undefined", "-fno-sanitize-recover=all", "-fno-omit-frame-pointer"]
env.Replace(AR="ar", AS="gcc", CC="gcc", CXX="g++", RANLIB="ranlib", SIZETOOL="size", PROGSUFFIX="")
env.Append(
    CCFLAGS=["-g", "-O1"] + SANITIZE,
    CXXFLAGS=["-std=gnu++17"],
    LINKFLAGS=SANITIZE + ["-pthread"],
)


def test_sources_at_o0(env, node):
    """The test files (GoogleTest cases, fakes) compile at -O0, still under both sanitizers; the firmware modules
    keep -O1, and so do the test_fuzz*.cpp loops, whose million rounds run in their own code.

    GoogleTest's macros under -O1 plus the sanitizers' instrumentation were the slow part of `pio test -e native`
    (test_bridge.cpp: 22 s of CPU at -O1, 8 s at -O0); the code under test is built exactly as before.
    """
    path = node.srcnode().get_abspath()
    if not path.startswith(env.subst("$PROJECT_TEST_DIR")) or os.path.basename(path).startswith("test_fuzz"):
        return node
    flags = [f for f in env["CCFLAGS"] if not (isinstance(f, str) and f.startswith("-O"))] + ["-O0"]
    return env.Object(node, CCFLAGS=flags)


env.AddBuildMiddleware(test_sources_at_o0)
target_bin = env.BuildProgram()
AlwaysBuild(env.Alias("exec", target_bin, "$SOURCE"))
Default([target_bin])
