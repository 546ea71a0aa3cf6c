"""The shared YCB-V catalogue and its one object resolver (:mod:`ycbv`)."""

import subprocess
import sys

import numpy as np
import pytest

import ycbv


@pytest.mark.parametrize("key", [14, np.int64(14), "14", "025", "025_mug", "mug", " mug "])
def test_every_form_names_the_mug(key):
    assert ycbv.obj_id_of(key) == 14 and ycbv.name_of(key) == "025_mug"


def test_three_digit_strings_are_ycb_codes_not_obj_ids():
    """``--objects 002 006`` means the master chef can and the mustard bottle (obj_ids 1 and 5)."""
    assert [ycbv.obj_id_of(k) for k in ("002", "006", "061")] == [1, 5, 21]


@pytest.mark.parametrize("key, obj_id_reading, code_reading", [("2", "003_cracker_box", "002_master_chef_can"),
                                                                ("11", "019_pitcher_base", "011_banana")])
def test_a_number_that_is_both_an_obj_id_and_a_code_is_refused(key, obj_id_reading, code_reading):
    with pytest.raises(ValueError, match=rf"ambiguous: obj_id {int(key)} is {obj_id_reading}, "
                                         rf"YCB code {int(key):03d} is {code_reading}"):
        ycbv.obj_id_of(key)


def test_unambiguous_one_and_two_digit_strings_are_obj_ids():
    assert ycbv.name_of("1") == "002_master_chef_can" and ycbv.name_of("13") == "024_bowl"


@pytest.mark.parametrize("key, message", [("026", "no YCB-Video object has YCB code '026'"),
                                          ("61", "neither an obj_id"), (True, "unknown"), (2.0, "int obj_id or a string")])
def test_bad_keys_say_why(key, message):
    with pytest.raises(ValueError, match=message):
        ycbv.obj_id_of(key)


def test_catalogue_facts():
    assert ycbv.NUM_CLASSES == len(ycbv.CLASS_NAMES) == 21
    assert [ycbv.CLASS_NAMES[i - 1] for i in sorted(ycbv.SYMMETRIC_IDS)] == [
        "024_bowl", "036_wood_block", "051_large_clamp", "052_extra_large_clamp", "061_foam_brick"]


def test_the_env_and_its_cli_resolve_objects_the_same_way(tmp_path):
    from ycb_grasp.sim.objects import resolve_names

    keys = ["002", "mug", "14", 21]
    assert resolve_names(keys) == [ycbv.name_of(k) for k in keys]
    run = subprocess.run([sys.executable, "-m", "ycb_grasp.cli", "evaluate", "--objects", "2", "--out", str(tmp_path)],
                         capture_output=True, text=True)
    assert run.returncode == 2 and run.stderr.strip().splitlines()[-1].startswith("ycb-grasp: error: '2' is ambiguous")
