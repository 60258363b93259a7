"""The one parameter schema (twin_common.schema): validation, unknown keys, the shipped
defaults and the docs table, for every core that uses it."""

from conftest import ROOT
import numpy as np
import pytest
from trajectory.reference import REFERENCE_SCHEMA
from twin_common.params_file import ParamsError, read_node_params
from twin_common.schema import JOINTS, Param, Schema
from twin_controller.computed_torque import CONTROLLER_SCHEMA
from twin_description.structure import FE_INPUT_SCHEMA, STRUCTURE_SCHEMA
from twin_plant.plant import PLANT_SCHEMA

SRC = ROOT / 'ws/src'
SCHEMA = Schema(
    'test',
    'x.',
    (
        Param('x.period_s', 'double', 's', 'a period', 'positive'),
        Param('x.count', 'int', '-', 'a count', 'nonnegative'),
        Param('x.flag', 'bool', '-', 'a flag'),
        Param('x.mode', 'string', '-', 'a mode', choices=('a', 'b')),
        Param('x.gains', 'double_array', '1/s', 'per joint', 'positive', size=JOINTS),
        Param('x.names', 'string_array', '-', 'names', size=2),
    ),
)
GOOD = {
    'x.period_s': 0.001,
    'x.count': 3,
    'x.flag': True,
    'x.mode': 'a',
    'x.gains': [1.0, 2.0, 3.0],
    'x.names': ['p', 'q'],
}


def test_valid_values_are_converted():
    values = {p.name: p.check(GOOD[p.name], 'f.yaml', n_joints=3) for p in SCHEMA}
    assert values['x.period_s'] == 0.001 and values['x.count'] == 3
    assert values['x.flag'] is True and values['x.names'] == ('p', 'q')
    np.testing.assert_array_equal(values['x.gains'], [1.0, 2.0, 3.0])
    assert not values['x.gains'].flags.writeable


@pytest.mark.parametrize(
    'name, value, match',
    [
        ('x.period_s', 0.0, r"f.yaml: key 'x.period_s'\[0\]: expected a finite value > 0"),
        ('x.period_s', float('nan'), r"'x.period_s'\[0\]: expected a finite value > 0"),
        ('x.period_s', 'fast', r"'x.period_s': expected a number, found 'fast'"),
        ('x.period_s', True, r"'x.period_s': expected a number"),
        ('x.count', 2.7, r"'x.count': expected an integer, found 2.7"),
        ('x.count', True, r"'x.count': expected an integer"),
        ('x.count', -1, r"'x.count': expected an integer >= 0"),
        ('x.flag', 1, r"'x.flag': expected a bool"),
        ('x.mode', 'c', r"'x.mode': expected one of a\|b, found 'c'"),
        ('x.gains', [1.0, 2.0], r"'x.gains': expected 3 values, found 2"),
        ('x.gains', [1.0, -2.0, 3.0], r"'x.gains'\[1\]: expected a finite value > 0"),
        ('x.gains', 'abc', r"'x.gains': expected a list of numbers"),
        ('x.names', ['p'], r"'x.names': expected 2 strings"),
    ],
)
def test_bad_values_name_file_key_and_expectation(name, value, match):
    with pytest.raises(ParamsError, match=match):
        SCHEMA[name].check(value, 'f.yaml', n_joints=3)


def test_unknown_key_names_the_closest_declared_one():
    with pytest.raises(
        ParamsError,
        match=r"key 'x.gainz': unknown test parameter \(did you "
        r"mean 'x.gains'\?\)",
    ):
        SCHEMA.select({**GOOD, 'x.gainz': [1.0]}, 'f.yaml')
    with pytest.raises(ParamsError, match=r"key 'x.mode': missing"):
        SCHEMA.select({k: v for k, v in GOOD.items() if k != 'x.mode'}, 'f.yaml')
    assert SCHEMA.select(GOOD, 'f.yaml')['gains'] == GOOD['x.gains']


@pytest.mark.parametrize(
    'schema, path, node',
    [
        (PLANT_SCHEMA, 'twin_plant/config/plant.yaml', 'plant_node'),
        (CONTROLLER_SCHEMA, 'twin_controller/config/controller.yaml', 'controller_node'),
    ],
)
def test_package_file_sets_exactly_its_schema(schema, path, node):
    """The package params file is the one place of the defaults: it sets every name."""
    assert set(read_node_params([SRC / path], node)) == set(schema.names)


def test_reference_file_and_parameter_sets_use_declared_names_only():
    names = set(read_node_params([SRC / 'trajectory/config/reference.yaml'], 'reference_node'))
    assert names <= set(REFERENCE_SCHEMA.names) and names
    for name in ('paper_as_printed', 'paper_self_consistent'):
        flat = read_node_params([SRC / f'twin_description/config/{name}.yaml'], 'any_node')
        assert set(flat) == set(STRUCTURE_SCHEMA.names) | set(FE_INPUT_SCHEMA.names), name


def test_misspelt_plant_key_fails_in_the_core_too():
    from twin_plant.plant import PlantConfig

    files = [
        SRC / 'twin_description/config/paper_as_printed.yaml',
        SRC / 'twin_plant/config/plant.yaml',
    ]
    flat = read_node_params(files, 'plant_node')
    flat['plant.controll_period_s'] = 0.002
    with pytest.raises(
        ParamsError,
        match=r"'plant.controll_period_s': unknown plant parameter "
        r"\(did you mean 'plant.control_period_s'\?\)",
    ):
        PlantConfig.from_params(flat, 'f.yaml')


def test_docs_table_is_generated_from_the_schemas():
    from twin_analysis.commands.description import parameter_tables

    assert (ROOT / 'docs/PARAMETERS.md').read_text() == parameter_tables(), (
        'docs/PARAMETERS.md is stale: regenerate with `twin params --schema`'
    )
    for schema in (PLANT_SCHEMA, CONTROLLER_SCHEMA, REFERENCE_SCHEMA, STRUCTURE_SCHEMA):
        for p in schema:
            assert f'`{p.name}`' in parameter_tables()
