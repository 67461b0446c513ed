"""The PLC's temperature block (registers 30..32): INT16 in 0.01 °C with validity flags."""

import pytest

from drivers.modbus_codec import RegisterMapError
from drivers.plc.registers import CellTemperatures
from sim_devices.sim_plc import temperature_registers


@pytest.mark.parametrize(("cell", "body"), [(21.37, 23.05), (-5.25, None), (None, 0.0)])
def test_the_driver_decodes_what_the_sim_encodes(cell, body):
    regs = temperature_registers(cell, body)
    assert regs == CellTemperatures(cell, body).to_registers()
    t = CellTemperatures.from_registers(regs)
    for got, want in ((t.cell_c, cell), (t.body_c, body)):
        assert got == (None if want is None else pytest.approx(want))


def test_negative_values_are_twos_complement():
    assert CellTemperatures(-0.01, None).to_registers() == [0xFFFF, 0, 1]


@pytest.mark.parametrize(
    ("registers", "match"),
    [([0, 0, 4], "TEMP_FLAGS"), ([0, 0], "temperature block"), ([0x10000, 0, 1], "16-bit")],
)
def test_a_malformed_block_is_refused_naming_the_register(registers, match):
    with pytest.raises(RegisterMapError, match=match):
        CellTemperatures.from_registers(registers)


def test_a_value_outside_int16_is_refused():
    with pytest.raises(RegisterMapError, match="BODY_T"):
        CellTemperatures(20.0, 400.0).to_registers()
