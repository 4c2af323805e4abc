import pytest
from numpy.testing import assert_allclose

from epipolar.core.errors import InputError
from epipolar.core.units import format_length, parse_length


@pytest.mark.parametrize("text, metres", [("25mm", 0.025), ("2.5cm", 0.025), ("0.025m", 0.025), ("1in", 0.0254),
                                          (" 30 mm ", 0.030), ("1e-3m", 0.001), ("40um", 4e-5), ("1ft", 0.3048)])
def test_parse_length_units(text, metres):
    assert_allclose(parse_length(text), metres, rtol=1e-12)


@pytest.mark.parametrize("bad", ["25", 25, 0.025])
def test_bare_number_is_refused_with_the_reason(bad):
    with pytest.raises(InputError, match="has no unit"):
        parse_length(bad, name="square")


def test_unknown_unit_and_garbage_and_nonpositive():
    with pytest.raises(InputError, match="unknown unit 'furlong'"):
        parse_length("3furlong")
    with pytest.raises(InputError, match="cannot read 'abc' as a length"):
        parse_length("abc")
    with pytest.raises(InputError, match="must be a positive length"):
        parse_length("-5mm")


def test_format_length_round_trips():
    for m in (0.025, 0.02423, 1.5, 0.0005):
        assert_allclose(parse_length(format_length(m)), m, rtol=1e-6)
