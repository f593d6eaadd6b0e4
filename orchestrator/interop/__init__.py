"""Interop: the robot track for other co-simulation tools.

- :mod:`.export`: SSP 1.0 packages, libcosim's OSP files, the closed loop as one FMU (FMU
  container), the FMI Cross-Check layout (``robotrack export ...``);
- :mod:`.fmi3`: the models as plain FMI 3.0 FMU files (``robotrack build --fmi-version 3 --out``),
  built by the core (:mod:`orchestrator.builder.build3`); SSP packages of FMI 3.0 FMUs
  (``robotrack export ssp --fmi-version 3``; with ``--native --ssp-version 2`` their sample clocks
  as SSP 2.0 clock connectors).

docs/third-party.md says, tool by tool, how to import the FMUs and what was measured.
"""

from ..commands import lazy, system_arguments

NATIVE_HELP = (
    "pack the built-in models' native C twins (compiled with the machine's C compiler; no Python "
    "needed by the importer)"
)


def add_commands(subparsers) -> None:
    """Register ``robotrack export {ssp,osp,container,crosscheck}``."""
    export = subparsers.add_parser(
        "export", help="export the system for third-party tools: SSP, OSP, FMU container, FMI cross-check"
    )
    formats = export.add_subparsers(dest="format", required=True)
    jacobi_step = "communication step [s] (default: the smallest sample_time / 10, for Jacobi importers)"
    stop = "stop time of the DefaultExperiment [s]"
    ssp = formats.add_parser("ssp", help="an SSP 1.0 package (SystemStructure.ssd, FMUs under resources/)")
    ssp.add_argument("output", metavar="OUT.ssp")
    system_arguments(ssp, jacobi_step, stop)
    ssp.add_argument(
        "--fmi-version",
        choices=["2", "3"],
        default="2",
        help="the FMI version of the packed built-in models: 2 (default) or 3, their FMI 3.0 twins",
    )
    ssp.add_argument("--native", action="store_true", help=NATIVE_HELP)
    ssp.add_argument(
        "--ssp-version",
        choices=["1", "2"],
        default="1",
        help="1 (default), or 2: SSP 2.0 with the FMI 3.0 sample clocks as clock connectors (needs "
        "--native --fmi-version 3; no importer installed here reads SSP 2.0)",
    )
    ssp.set_defaults(handler=lazy(f"{__name__}.export", "command_ssp"))

    osp = formats.add_parser("osp", help="libcosim's OspSystemStructure.xml with the FMUs, in a folder")
    osp.add_argument("output", metavar="DIR")
    system_arguments(osp, jacobi_step, stop)
    osp.add_argument("--native", action="store_true", help=NATIVE_HELP)
    osp.set_defaults(handler=lazy(f"{__name__}.export", "command_osp"))

    container = formats.add_parser("container", help="the closed loop as one FMU (FMU container)")
    container.add_argument("output", metavar="OUT.fmu")
    system_arguments(container, "internal step [s] (default: the scenario's step, 1 ms)", stop)
    container.add_argument("--native", action="store_true", help=NATIVE_HELP)
    container.set_defaults(handler=lazy(f"{__name__}.export", "command_container"))

    crosscheck = formats.add_parser(
        "crosscheck", help="the FMUs in the FMI Cross-Check layout, with references"
    )
    crosscheck.add_argument("output", metavar="DIR")
    crosscheck.add_argument("--stop-time", type=float, help="length of the reference runs [s] (default 2)")
    crosscheck.set_defaults(handler=lazy(f"{__name__}.export", "command_crosscheck"))
