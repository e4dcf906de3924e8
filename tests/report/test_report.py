"""The evaluation report (pgr2m.report, ``pgr2m eval report``) on small synthetic inputs written in tmp_path."""

from __future__ import annotations

import json

import pytest

from pgr2m.cli import main
from pgr2m.errors import InputError
from pgr2m.report import build_report, load_generation, load_training_run, render_markdown, write_report

METRICS = ("top1", "top2", "top3", "fid", "mm_dist", "diversity")


def _block(values: dict[str, tuple[float, float]]) -> dict:
    return {k: {"mean": m, "ci95": c} for k, (m, c) in values.items()}


def _entry(generated: dict[str, tuple[float, float]], repeats: int = 3) -> dict:
    real = {"top1": (0.5, 0.01), "top2": (0.7, 0.02), "top3": (0.8, 0.003), "mm_dist": (2.9744, 0.0081),
            "diversity": (9.5031, 0.085)}
    return {"generated": _block(generated), "real": _block(real), "repeats": repeats, "samples_per_repeat": 64,
            "per_repeat": [{k: v[0] for k, v in generated.items()}] * repeats,
            "protocol": {"batch_size": 32, "mm_generations": 30, "mm_times": 5, "repeats": 20}}


def _generated(shift: float, mm: bool) -> dict[str, tuple[float, float]]:
    g = {"top1": (0.45 + shift, 0.0021), "top2": (0.65 + shift, 0.0032), "top3": (0.75 + shift, 0.0024),
         "fid": (0.3 - shift, 0.0123), "mm_dist": (3.1 - shift, 0.0115), "diversity": (9.6 + shift, 0.0904)}
    if mm:
        g["multimodality"] = (1.0 + shift, 0.046)
    return g


def write_generation(path, tok_a: str, tok_b: str, repeats: int = 3, mm: bool = True):
    doc = {"data": "/data/hml", "evaluator": "/runs/evaluator/best", "mm": mm, "model": "/runs/refine",
           "model_hash": "ab" * 32, "seed": 0, "split": "test", "tokenizers": [tok_a, tok_b],
           "results": {f"reconstruction:{tok_a}": _entry(_generated(0.05, False), repeats),
                       f"reconstruction:{tok_b}": _entry(_generated(0.06, False), repeats),
                       "como": _entry(_generated(0.0, mm), repeats),
                       "pgr2m": _entry(_generated(0.01, mm), repeats)}}
    path.write_text(json.dumps(doc, indent=2))
    return path


def write_tokenizer(path, tok_a: str, tok_b: str):
    doc = {tok_a: {"backend": "como", "checkpoint": f"{tok_a}/best", "clips": 10, "frames": 900,
                   "mpjpe_mm": [35.94], "num_stages": 0, "orthogonality_categories": 0.0679,
                   "orthogonality_codes": 0.0441, "recon_loss": 0.1318},
           tok_b: {"backend": "pgr2m", "checkpoint": f"{tok_b}/best", "clips": 10, "frames": 900,
                   "mpjpe_mm": [40.96, 38.97, 35.83, 33.78], "num_stages": 3, "orthogonality_categories": 0.1503,
                   "orthogonality_codes": 0.0775, "recon_loss": 0.1067, "perplexity_whole_set": 235.97,
                   "perplexity_per_clip": 14.46, "perplexity_stages_whole_set": [219.02, 232.86, 239.75],
                   "perplexity_stages_per_clip": [10.5, 12.9, 15.0]}}
    path.write_text(json.dumps(doc, indent=2))
    return path


def write_run(folder, kind: str, tokenizer: bool):
    folder.mkdir(parents=True)
    if tokenizer:
        train = ["split,step,lr,loss,recon_loss"] + [f"train,{s},1e-4,{1 / s + 0.2:.6g},{1 / s + 0.1:.6g}"
                                                     for s in range(10, 210, 10)]
        val = ["split,step,val_recon_loss,val_mpjpe_mm"] + [f"val,{s},{1 / s + 0.15:.6g},{50 - s / 10:.6g}"
                                                            for s in (50, 100, 150, 200)]
    else:
        train = ["split,step,lr,loss"] + [f"train,{s},1e-4,{5 - s / 100:.6g}" for s in range(10, 210, 10)]
        val = ["split,step,val_loss"] + [f"val,{s},{4.5 - s / 100:.6g}" for s in (100, 200)]
    (folder / "train_log.csv").write_text("\n".join(train) + "\n")
    (folder / "val_log.csv").write_text("\n".join(val) + "\n")
    (folder / "last").mkdir()
    (folder / "last" / "config.json").write_text(json.dumps(
        {"kind": kind, "config": {}, "extra": {"step": 200, "best": 0.16, "select": "val_loss",
                                               "config_name": "tiny"}}))
    return folder


@pytest.fixture
def inputs(tmp_path):
    tok_a, tok_b = str(tmp_path / "tok-como"), str(tmp_path / "tok-pgr2m")
    gen = write_generation(tmp_path / "gen.json", tok_a, tok_b)
    tok = write_tokenizer(tmp_path / "tok.json", tok_a, tok_b)
    runs = [("tokenizer", write_run(tmp_path / "tok-run", "tokenizer", True)),
            ("refine", write_run(tmp_path / "refine-run", "refine_transformer", False))]
    return gen, tok, runs


def _rows(markdown: str) -> dict[str, str]:
    """Table I's rows by method name."""
    section = markdown.split("## Table I", 1)[1].split("\n## ", 1)[0]
    return {ln.split("|")[1].strip(): ln for ln in section.splitlines() if ln.startswith("| ")}


def test_table_i_rows_and_order(inputs):
    gen, tok, runs = inputs
    md = render_markdown(build_report(gen, tok, runs, commands=["pgr2m eval generation --model `x` | tee"]))
    rows = _rows(md)
    assert rows["Real motion"] == ("| Real motion | 0.500 ± 0.010 | 0.700 ± 0.020 | 0.800 ± 0.003 | – | "
                                   "2.974 ± 0.008 | 9.503 ± 0.085 | – |")
    assert rows["CoMo"] == ("| CoMo | 0.450 ± 0.002 | 0.650 ± 0.003 | 0.750 ± 0.002 | 0.300 ± 0.012 | "
                            "3.100 ± 0.011 | 9.600 ± 0.090 | 1.000 ± 0.046 |")
    assert rows["PGR²M"].startswith("| PGR²M | 0.460 ± 0.002 | 0.660 ± 0.003 |")
    assert rows["CoMo reconstruction"].startswith("| CoMo reconstruction | 0.500 ± 0.002 |")
    assert rows["PGR²M reconstruction"].endswith("| 9.660 ± 0.090 | – |")
    assert list(rows) == ["Method", "Real motion", "CoMo reconstruction", "PGR²M reconstruction", "CoMo", "PGR²M"]
    assert "| Method | Top-1 ↑ | Top-2 ↑ | Top-3 ↑ | FID ↓ | MM-Dist ↓ | Diversity → | MModality ↑ |" in md
    # reconstruction tables: MPJPE per stage, perplexity per stage, orthogonality
    assert "| CoMo | 35.9 | – | – | – |" in md and "| PGR²M | 41.0 | 39.0 | 35.8 | 33.8 |" in md
    assert "| PGR²M | 219.0 | 232.9 | 239.8 |" in md
    assert "| CoMo | 0 | 35.9 | 0.1318 | – | – | 0.0679 | 0.0441 |" in md
    # setup, commands verbatim in a fence longer than their backticks, relative plot links
    assert "R = 3 passes" in md and "ab" * 32 in md
    assert "```sh\npgr2m eval generation --model `x` | tee\n```" in md
    for png in ("generation.png", "reconstruction.png", "training.png"):
        assert f"]({png})" in md
    assert "## Discussion" in md and "_No discussion yet._" in md
    assert "does not record the split" in md                    # an older file without "split"


def test_tokenizer_split_is_reported_when_recorded(inputs, tmp_path):
    gen, tok, runs = inputs
    doc = json.loads(tok.read_text())
    for rec in doc.values():
        rec["split"] = "test"
    (tmp_path / "tok_split.json").write_text(json.dumps(doc))
    md = render_markdown(build_report(gen, tmp_path / "tok_split.json", runs))
    assert "**test** split" in md and "does not record the split" not in md


def test_multimodality_from_a_separate_run(inputs, tmp_path):
    gen_mm_less, tok, runs = inputs
    doc = json.loads(gen_mm_less.read_text())
    for entry in doc["results"].values():
        entry["generated"].pop("multimodality", None)
    doc["mm"] = False
    main_json = tmp_path / "gen_main.json"
    main_json.write_text(json.dumps(doc))
    mm_json = write_generation(tmp_path / "gen_mm.json", "/runs/tok-como", "/runs/tok-pgr2m", repeats=1, mm=True)
    md = render_markdown(build_report(main_json, tok, runs, mm_generation=mm_json))
    rows = _rows(md)
    assert rows["CoMo"].endswith("| 9.600 ± 0.090 | 1.000 |")          # the single-pass MM: a mean alone
    assert rows["CoMo reconstruction"].endswith("| – |")
    assert "from the separate run" in md and "1 pass of 64 pairs" in md
    not_mm = tmp_path / "not_mm.json"
    not_mm.write_text(json.dumps(doc))
    with pytest.raises(InputError, match="not an --mm run"):
        build_report(main_json, tok, runs, mm_generation=not_mm)
    other = json.loads(mm_json.read_text())
    other["model_hash"] = "cd" * 32
    (tmp_path / "other.json").write_text(json.dumps(other))
    with pytest.raises(InputError, match="model_hash"):
        build_report(main_json, tok, runs, mm_generation=tmp_path / "other.json")


def test_single_pass_shows_means_only(tmp_path):
    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    gen = load_generation(write_generation(tmp_path / "g.json", a, b, repeats=1, mm=False), {a: "como", b: "pgr2m"})
    md = render_markdown(build_report(tmp_path / "g.json", write_tokenizer(tmp_path / "t.json", a, b)))
    assert gen.repeats == 1 and not gen.mm
    assert _rows(md)["CoMo"] == "| CoMo | 0.450 | 0.650 | 0.750 | 0.300 | 3.100 | 9.600 | – |"
    assert "no confidence interval" in md and "not measured" in md


def _assert_picture(path, min_size=(300, 200)):
    from PIL import Image

    with Image.open(path) as im:
        assert im.format == "PNG" and im.size[0] >= min_size[0] and im.size[1] >= min_size[1]
        colours = im.convert("RGB").getcolors(maxcolors=1 << 20)
        assert colours is not None and len(colours) > 20  # text, lines and bars, not one flat colour


def test_write_report_pictures_and_reproducible(inputs, tmp_path):
    pytest.importorskip("matplotlib")
    gen, tok, runs = inputs
    report = build_report(gen, tok, runs, title="Tiny report", commands=["echo hi"], notes="Looks *fine*.\n")
    files = write_report(report, tmp_path / "out1")
    for p in (files.generation, files.reconstruction, files.training):
        _assert_picture(p)
    md = files.markdown.read_text(encoding="utf-8")
    assert md.startswith("# Tiny report\n") and "## Discussion\n\n<!--" in md and "Looks *fine*." in md
    again = write_report(build_report(gen, tok, runs, title="Tiny report", commands=["echo hi"],
                                      notes="Looks *fine*.\n"), tmp_path / "out2")
    names = sorted(p.name for p in (tmp_path / "out1").iterdir())
    assert names == ["README.md", "generation.png", "reconstruction.png", "training.png"]
    assert sorted(p.name for p in (tmp_path / "out2").iterdir()) == names
    for name in names:
        assert (tmp_path / "out1" / name).read_bytes() == (tmp_path / "out2" / name).read_bytes(), name
    assert again.training is not None


def test_cli(inputs, tmp_path, capsys):
    pytest.importorskip("matplotlib")
    gen, tok, runs = inputs
    notes = tmp_path / "notes.md"
    notes.write_text("PGR²M beats CoMo on FID here.\n")
    out = tmp_path / "report"
    rc = main(["eval", "report", "--generation", str(gen), "--tokenizer", str(tok),
               "--runs", f"tok={runs[0][1]}", str(runs[1][1]), "--title", "CLI report", "--notes", str(notes),
               "--command", "pgr2m eval tokenizer a b --json tok.json", "--command", "pgr2m eval generation",
               "--out", str(out)])
    assert rc == 0
    md = (out / "README.md").read_text(encoding="utf-8")
    assert "PGR²M beats CoMo on FID here." in md
    assert "pgr2m eval tokenizer a b --json tok.json\npgr2m eval generation\n" in md
    assert "| tok | tokenizer | tiny | 200 |" in md and "| refine-run | refine_transformer |" in md
    assert "wrote" in capsys.readouterr().out
    # a user's mistake: status 2 and one line naming the file
    rc = main(["eval", "report", "--generation", str(tok), "--tokenizer", str(tok), "--out", str(out)])
    assert rc == 2 and "--tokenizer" in capsys.readouterr().err


def test_bad_inputs(inputs, tmp_path):
    gen, tok, runs = inputs
    with pytest.raises(InputError, match=r"nope\.json: no such file; expected .*eval generation"):
        build_report(tmp_path / "nope.json", tok)
    with pytest.raises(InputError, match=r"tok\.json: no 'results' object.*pass it as --tokenizer"):
        build_report(tok, tok)
    with pytest.raises(InputError, match=r"gen\.json: this is a generation JSON"):
        build_report(gen, gen)
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(InputError, match=r"broken\.json: not valid JSON"):
        build_report(gen, broken)
    doc = json.loads(gen.read_text())
    doc["results"]["como"]["generated"]["fid"] = {"mean": "low", "ci95": 0}
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    with pytest.raises(InputError, match=r"bad\.json: results\.como\.generated\.fid\.mean should be a number"):
        build_report(bad, tok)
    tdoc = json.loads(tok.read_text())
    del next(iter(tdoc.values()))["mpjpe_mm"]
    bad_tok = tmp_path / "bad_tok.json"
    bad_tok.write_text(json.dumps(tdoc))
    with pytest.raises(InputError, match=r"bad_tok\.json: .* lacks mpjpe_mm"):
        build_report(gen, bad_tok)
    empty = tmp_path / "empty-run"
    empty.mkdir()
    with pytest.raises(InputError, match=r"empty-run: no train_log\.csv \(run 'x'\)"):
        load_training_run("x", empty)
    with pytest.raises(InputError, match=r"missing-run: no such folder"):
        build_report(gen, tok, [("m", tmp_path / "missing-run")])
    with pytest.raises(InputError, match="given twice"):
        build_report(gen, tok, [runs[0], runs[0]])
    (empty / "train_log.csv").write_text("split,step,lr\ntrain,1,0.1\n")
    with pytest.raises(InputError, match="no loss column"):
        load_training_run("x", empty)


def test_feet_and_floor_table_from_the_generation_json(inputs, tmp_path):
    from pgr2m.data.procedural import wave
    from pgr2m.evaluation.foot_eval import feet_block
    from pgr2m.evaluation.foot_metrics import measure_feet, summarise_feet

    gen, tok, runs = inputs
    assert "## Feet and floor" not in render_markdown(build_report(gen, tok, runs))    # older files: no table
    still = wave(seconds=2.0).positions
    sunk = still.copy()
    sunk[..., 1] -= 0.02
    s = lambda *clips: summarise_feet([measure_feet(c, 20.0) for c in clips])  # noqa: E731
    doc = json.loads(gen.read_text())
    doc["feet"] = feet_block({"before": s(still), "after": s(still)},
                             {"pgr2m": {"before": s(sunk), "after": s(still)}}, applied=False, limit=1)
    gen.write_text(json.dumps(doc))
    md = render_markdown(build_report(gen, tok, runs))
    assert "## Feet and floor" in md and "| measure | Real before | Real after | PGR²M before | PGR²M after |" in md
    section = md.split("## Feet and floor", 1)[1].split("\n## ", 1)[0]
    rows = {ln.split("|")[1].strip(): ln for ln in section.splitlines() if ln.startswith("| ")}
    assert rows["frames with a foot below the floor (%)"] == ("| frames with a foot below the floor (%) | 0.0 | 0.0 | "
                                                             "100.0 | 0.0 |")
    assert rows["deepest penetration per clip, mean / max (cm)"].endswith("| 2.00 / 2.00 | 0.00 / 0.00 |")
