"""SSP 2.0 with clock connectors: ``robotrack export ssp --ssp-version 2 --native --fmi-version 3``
(issue 32, item 4).

The package holds the clocked native FMI 3.0 FMUs; its SSD validates against SSP 2.0's schemas
(pyssp_standard's copy of them), types every connector as the FMU's variable (Float64, Int32),
declares each input clock as a connector typed ``ssc:Clock`` with the component's sample time,
and associates each clocked output to its clock. No importer installed here reads SSP 2.0
(docs/third-party.md), so what the FMUs inside do is checked with our master: the package's own
FMUs, ticked, give the clocked run of the built ones bit for bit.
"""

from __future__ import annotations

import importlib.util
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description

from orchestrator import Experiment, default_system, simulate
from orchestrator.interop.export import SSC_NS, SSD_NS, SSV_NS, ExportError, write_ssp
from orchestrator.system.description import parse_assignments

pytestmark = pytest.mark.fmu

EXPERIMENT = Experiment(stop_time=0.3)


def _schema():
    if importlib.util.find_spec("pyssp_standard") is None or importlib.util.find_spec("xmlschema") is None:
        pytest.skip("pyssp_standard or xmlschema is not installed (the test extras)")
    import pyssp_standard
    import xmlschema

    folder = Path(pyssp_standard.__file__).parent / "resources" / "ssp2"
    return xmlschema.XMLSchema(str(folder / "SystemStructureDescription.xsd"))


@pytest.fixture(scope="module")
def package(build_dir, tmp_path_factory):
    """The default system with a 0.5 ms servo and generator, as SSP 2.0: (path, SSD text)."""
    system = default_system().with_parameters(
        parse_assignments(["servo.sample_time=0.0005", "trajectory.sample_time=0.0005"])
    )
    target = tmp_path_factory.mktemp("ssp2") / "track.ssp"
    write_ssp(system, EXPERIMENT, target, build_dir=build_dir, fmi_version=3, native=True, ssp_version=2)
    with zipfile.ZipFile(target) as archive:
        return target, system, archive.read("SystemStructure.ssd").decode()


def _components(ssd: str) -> dict[str, ET.Element]:
    root = ET.fromstring(ssd)
    return {c.get("name"): c for c in root.iter(f"{{{SSD_NS}}}Component")}


def test_the_ssd_is_ssp_2_0_and_valid_against_its_schemas(package):
    _, _, ssd = package
    schema = _schema()
    assert ET.fromstring(ssd).get("version") == "2.0"
    schema.validate(ssd)
    broken = ssd.replace('intervalVariability="fixed"', 'intervalVariability="weekly"', 1)
    assert broken != ssd and not schema.is_valid(broken), "the schema checks the clock's attributes"


def test_each_input_clock_is_a_connector_with_the_components_sample_time(package):
    _, _, ssd = package
    components = _components(ssd)
    for name in ("servo", "trajectory"):
        (clock,) = [
            c
            for c in components[name].iter(f"{{{SSD_NS}}}Connector")
            if c.find(f"{{{SSC_NS}}}Clock") is not None
        ]
        assert (clock.get("name"), clock.get("kind")) == ("sample_clock", "input")
        typed = clock.find(f"{{{SSC_NS}}}Clock")
        assert typed.get("intervalVariability") == "fixed", "the FMU's own (a period set by a parameter)"
        assert float(typed.get("intervalDecimal")) == 0.0005, "the sample_time the package sets"
    plant = components["plant"]
    assert plant.find(f".//{{{SSC_NS}}}Clock") is None and plant.find(f".//{{{SSD_NS}}}Clock") is None


def test_connectors_are_typed_and_clocked_as_the_fmus_variables(package):
    target, _, ssd = package
    components = _components(ssd)
    with zipfile.ZipFile(target) as archive:
        folder = target.parent / "unpacked"
        archive.extractall(folder)
    checked = 0
    for name, component in components.items():
        description = read_model_description(str(folder / component.get("source")))
        variables = {v.name: v for v in description.modelVariables}
        for connector in component.iter(f"{{{SSD_NS}}}Connector"):
            variable = variables[connector.get("name")]
            (typed,) = [e for e in connector if e.tag.startswith(f"{{{SSC_NS}}}")]
            assert typed.tag == f"{{{SSC_NS}}}{variable.type}", (name, variable.name)
            clocks = [e.get("name") for e in connector.iter(f"{{{SSD_NS}}}Clock")]
            assert clocks == [c.name for c in (variable.clocks or [])], (name, variable.name)
            checked += len(clocks)
        for parameter in component.iter(f"{{{SSV_NS}}}Parameter"):
            (typed,) = list(parameter)
            assert typed.tag == f"{{{SSV_NS}}}{variables[parameter.get('name')].type}"
    assert checked >= 15, "the servo's and the generator's outputs name their clock"


def test_the_packages_fmus_ticked_give_the_clocked_run(package, build_dir):
    """What a clock-aware SSP 2.0 importer would run: the FMUs inside, with their clocks."""
    target, system, ssd = package
    folder = target.parent / "ticked"
    with zipfile.ZipFile(target) as archive:
        archive.extractall(folder)
    sources = {name: folder / c.get("source") for name, c in _components(ssd).items()}
    packed = replace(system, components=[replace(c, fmu=sources[c.name]) for c in system.components])
    experiment = replace(EXPERIMENT, step_size=0.0025)  # five ticks a communication step
    ours = simulate(system, experiment, build_dir=build_dir, fmi_version=3, native=True, clocks=True)
    theirs = simulate(packed, experiment, build_dir=build_dir, fmi_version=3, clocks=True)
    assert ours.rows.dtype.names == theirs.rows.dtype.names
    for column in ours.rows.dtype.names:
        np.testing.assert_array_equal(theirs.rows[column], ours.rows[column], err_msg=column)


def test_ssp_2_0_is_refused_without_the_native_fmi3_fmus_and_other_versions_are_refused(tmp_path):
    target = tmp_path / "refused.ssp"
    with pytest.raises(
        ExportError, match=r"ssp_version = 2 with native = False, fmi_version = 2: .*--native"
    ):
        write_ssp(default_system(), EXPERIMENT, target, ssp_version=2)
    with pytest.raises(ExportError, match=r"ssp_version = 2 with native = False, fmi_version = 3"):
        write_ssp(default_system(), EXPERIMENT, target, fmi_version=3, ssp_version=2)
    with pytest.raises(ExportError, match=r"ssp_version = 3: must be 1 or 2"):
        write_ssp(default_system(), EXPERIMENT, target, ssp_version=3)
    assert not target.exists(), "refused before any work"
