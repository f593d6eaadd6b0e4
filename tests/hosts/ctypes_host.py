"""A minimal FMI 2.0 host in plain ctypes, for any Python 3 (standard library only, no fmpy).

    python ctypes_host.py UNZIPDIR MODEL_IDENTIFIER GUID OUTPUT.json [--steps N] [--torque X]

Loads ``UNZIPDIR/binaries/linux64/MODEL_IDENTIFIER.so`` (a TrackPlant), instantiates it, sets
``torque`` (value reference from the model description) to X N.m, steps N times at 1 ms and
writes ``theta`` after each step, the logger's messages and the shared libraries named
``libpython*`` that this process maps before and after (``/proc/self/maps``). Run by
``tests/test_loader.py`` under a python3 linked statically (Debian's ``/usr/bin/python3.X``),
whose interpreter the FMU's loader must use instead of loading a second one. Leaves with
``os._exit(0)`` after the file is written (SPEC section 6).
"""

import argparse
import ctypes
import json
import os
import sys
import xml.etree.ElementTree as ET


def libpython_maps() -> list:
    with open("/proc/self/maps") as maps:
        paths = {line.split()[-1] for line in maps if "/" in line}
    return sorted(p for p in paths if os.path.basename(p).startswith("libpython"))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("unzipdir")
    parser.add_argument("identifier")
    parser.add_argument("guid")
    parser.add_argument("output")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--torque", type=float, default=0.2)
    args = parser.parse_args()
    before = libpython_maps()
    root = ET.parse(os.path.join(args.unzipdir, "modelDescription.xml")).getroot()
    refs = {v.get("name"): int(v.get("valueReference")) for v in root.iter("ScalarVariable")}

    messages = []
    logger_type = ctypes.CFUNCTYPE(
        None, ctypes.c_void_p, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_char_p
    )

    def logger(environment, instance, status, category, message):
        messages.append(message.decode(errors="replace") if message else "")

    class Callbacks(ctypes.Structure):
        _fields_ = [
            ("logger", logger_type),
            ("allocateMemory", ctypes.c_void_p),
            ("freeMemory", ctypes.c_void_p),
            ("stepFinished", ctypes.c_void_p),
            ("componentEnvironment", ctypes.c_void_p),
        ]

    libc = ctypes.CDLL(None)
    callbacks = Callbacks(
        logger_type(logger),
        ctypes.cast(libc.calloc, ctypes.c_void_p).value,
        ctypes.cast(libc.free, ctypes.c_void_p).value,
        None,
        None,
    )
    fmu = ctypes.CDLL(os.path.join(args.unzipdir, "binaries", "linux64", f"{args.identifier}.so"))
    fmu.fmi2Instantiate.restype = ctypes.c_void_p
    fmu.fmi2Instantiate.argtypes = [
        ctypes.c_char_p,
        ctypes.c_int,
        ctypes.c_char_p,
        ctypes.c_char_p,
        ctypes.POINTER(Callbacks),
        ctypes.c_int,
        ctypes.c_int,
    ]
    uri = "file://" + os.path.join(os.path.abspath(args.unzipdir), "resources")
    c = fmu.fmi2Instantiate(b"plant", 1, args.guid.encode(), uri.encode(), ctypes.byref(callbacks), 0, 0)
    result = {"instantiated": bool(c), "theta": [], "messages": messages, "before": before}
    if c:
        c = ctypes.c_void_p(c)
        real = ctypes.c_double
        vr = (ctypes.c_uint * 1)()

        def check(status, call):
            if status != 0:
                raise RuntimeError(f"{call} returned {status}: {messages}")

        fmu.fmi2SetupExperiment.argtypes = [ctypes.c_void_p, ctypes.c_int, real, real, ctypes.c_int, real]
        fmu.fmi2DoStep.argtypes = [ctypes.c_void_p, real, real, ctypes.c_int]
        check(fmu.fmi2SetupExperiment(c, 0, 0.0, 0.0, 0, 0.0), "fmi2SetupExperiment")
        check(fmu.fmi2EnterInitializationMode(c), "fmi2EnterInitializationMode")
        check(fmu.fmi2ExitInitializationMode(c), "fmi2ExitInitializationMode")
        value = (real * 1)(args.torque)
        vr[0] = refs["torque"]
        check(fmu.fmi2SetReal(c, vr, 1, value), "fmi2SetReal")
        for k in range(args.steps):
            check(fmu.fmi2DoStep(c, k * 1e-3, 1e-3, 1), "fmi2DoStep")
            vr[0] = refs["theta"]
            check(fmu.fmi2GetReal(c, vr, 1, value), "fmi2GetReal")
            result["theta"].append(value[0])
        check(fmu.fmi2Terminate(c), "fmi2Terminate")
    result["after"] = libpython_maps()
    result["executable"] = sys.executable
    with open(args.output, "w") as file:
        json.dump(result, file)
        file.flush()
        os.fsync(file.fileno())
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    main()
