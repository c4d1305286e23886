import numpy as np

from acms_fmu import ACMSParams
from acms_fmu.actuation import allocation_matrix
from acms_fmu.frames import flu_to_frd
from bridge.airframe import effectiveness, px4_airframe


def test_px4_effectiveness_equals_our_allocation_in_frd():
    p = ACMSParams()
    A = allocation_matrix(p.rotors)  # FLU, per newton of thrust
    A_frd = np.vstack([flu_to_frd(A[0:3].T).T, flu_to_frd(A[3:6].T).T])
    np.testing.assert_allclose(effectiveness(p), A_frd, atol=1e-12)


def test_snippet_lists_every_rotor_and_output():
    text = px4_airframe()
    assert "CA_ROTOR_COUNT 8" in text and "CA_ROTOR7_KM" in text
    assert "HIL_ACT_FUNC1 101" in text and "HIL_ACT_FUNC9 201" in text
    assert text.count("param set-default") == 2 + 8 * 8 + 8 + 3
