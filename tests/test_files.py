"""Atomic writes: whole or nothing, normal permissions."""

import os
import stat

import pytest

from pgr2m.files import atomic_path, write_text_atomic


def test_atomic_write_and_permissions(tmp_path):
    p = write_text_atomic(tmp_path / "a" / "x.txt", "hello")
    assert p.read_text() == "hello"
    mode = stat.S_IMODE(os.stat(p).st_mode)
    assert mode == 0o666 & ~_umask()


def test_failure_leaves_nothing(tmp_path):
    target = tmp_path / "y.bin"
    with pytest.raises(RuntimeError):
        with atomic_path(target) as tmp:
            tmp.write_bytes(b"partial")
            raise RuntimeError("boom")
    assert not target.exists() and list(tmp_path.iterdir()) == []


def _umask():
    m = os.umask(0)
    os.umask(m)
    return m


@pytest.mark.parametrize("reader", ["joint map", "retarget profile", "recipe"])
def test_user_files_fail_in_one_line_naming_path_problem_and_kind(tmp_path, reader):
    """The JSON/TOML files users name (joint maps, retarget profiles, recipes) share one reader's messages."""
    from pgr2m.character.mapping import load_user_map
    from pgr2m.data.retarget import load_profile
    from pgr2m.errors import InputError, PGR2MError
    from pgr2m.recipe import load_recipe

    load, suffix, kind = {"joint map": (load_user_map, ".json", "a joint map .json file"),
                          "retarget profile": (load_profile, ".json", "a retarget profile .json file"),
                          "recipe": (load_recipe, ".toml", "a recipe .toml file")}[reader]
    (tmp_path / f"folder{suffix}").mkdir()
    (tmp_path / f"latin1{suffix}").write_bytes("{\"name\": \"caf\xe9\"}".encode("latin-1"))
    (tmp_path / f"broken{suffix}").write_text("{not json" if suffix == ".json" else "[recipe\n")
    os.mkfifo(tmp_path / f"pipe{suffix}")                      # read, it hung (an audit)
    cases = {"missing": "no such file; expected " + kind, "folder": "is a folder; expected " + kind,
             "pipe": "not a regular file; expected " + kind}
    if suffix == ".json":
        cases.update({"latin1": "not UTF-8 text; expected " + kind, "broken": "not valid JSON"})
    for name, why in cases.items():
        path = tmp_path / f"{name}{suffix}"
        with pytest.raises(InputError) as info:
            load(path)
        msg = str(info.value)
        assert msg.startswith(f"{path}: ") and why in msg and "\n" not in msg, msg
    if suffix == ".toml":  # TOML problems are the recipe's own report (a PGR2MError listing every problem)
        with pytest.raises(PGR2MError, match="not valid TOML"):
            load(tmp_path / "broken.toml")


def test_file_stems_are_ascii_and_one_rule_for_every_writer():
    # generate, the demo and recipes each had a rule of their own (the demo's kept non-ASCII letters)
    from pgr2m.files import file_stem

    assert file_stem("A person waves the right hand!") == "a_person_waves_the_right_hand"
    assert file_stem("CoMo vs PGR²M", "-", None) == "como-vs-pgr2m"
    assert file_stem("a person walks forward, slowly and very carefully, then stops") == \
        "a_person_walks_forward_slowly_and_very_c"
    assert file_stem("a person dances a café tango") == "a_person_dances_a_caf_tango"
    assert file_stem("¿¡!", limit=None) == file_stem("") == "motion"
