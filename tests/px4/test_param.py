"""PX4-Autopilot test/mavsdk_tests/test_param_ftp.py, ported to `gustpilot sim` without MAVLink FTP.

PX4's cases download all parameters twice (the PARAM_VALUE stream and @PARAM/param.pck over FTP)
and compare them, and upload one parameter as a param.pck over FTP. The FTP halves are another
branch's (docs/vehicle.md); these are the parameter-protocol halves: the PARAM_VALUE download
(checked against each parameter read by name) and the upload as PARAM_SET."""

import pytest

from autopilot_tester import AutopilotTester


def test_parameters_download(tester: AutopilotTester) -> None:
    """PX4 case test_parameters_download_via_ftp, its reference half: MAVSDK's get_all_params (the
    PARAM_VALUE stream); every parameter read again by name has the same value (PX4 asserts more
    than 100 parameters, the size of its table: here the vehicle's table, docs/vehicle.md)."""
    all_params = tester.get_all_params()
    names = [p.name for p in all_params.int_params] + [p.name for p in all_params.float_params]
    assert len(names) == len(set(names)), "a parameter downloaded twice"
    for required in ("MPC_THR_HOVER", "MIS_TAKEOFF_ALT", "NAV_RCL_ACT", "NAV_DLL_ACT", "COM_RCL_EXCEPT",
                     "MAV_SYS_ID", "SYS_AUTOSTART"):
        assert required in names, "%s not downloaded" % required
    differences = ["%s: %s, read %s" % (p.name, p.value, tester.get_param_int(p.name))
                   for p in all_params.int_params if tester.get_param_int(p.name) != p.value]
    differences += ["%s: %s, read %s" % (p.name, p.value, tester.get_param_float(p.name))
                    for p in all_params.float_params if tester.get_param_float(p.name) != p.value]
    assert not differences, "%d parameters differ: %s" % (len(differences), differences)


def test_parameters_upload(tester: AutopilotTester) -> None:
    """PX4 case test_parameters_upload_via_ftp, as PARAM_SET: a float parameter set to its value + 1
    reads back so, then is restored (PX4's MPC_XY_P is not in this table: NAV_ACC_RAD)."""
    name = "NAV_ACC_RAD"
    original = tester.get_param_float(name)
    updated = original + 1.0
    tester.set_param_float(name, updated)
    assert tester.get_param_float(name) == pytest.approx(updated)
    tester.set_param_float(name, original)
    assert tester.get_param_float(name) == pytest.approx(original)
