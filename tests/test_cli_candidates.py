"""`genhoi generate --candidates N`: every candidate's verdict in summary.json, the chosen one checked."""

import json
from pathlib import Path

import pytest

from genhoi_core.cli import main
from genhoi_core.sequence import HOISequence

BOX = Path(__file__).resolve().parents[1] / "genhoi_core" / "assets" / "objects" / "box.obj"
FAST = ["--steps", "2", "--frames", "40", "--no-video"]


def test_summary_lists_every_candidate_and_the_chosen_ones_report(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["generate", "lift the box and put it down", "--object", str(BOX), "--out", str(out), *FAST,
                 "--candidates", "3"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    candidates = summary["candidates"]
    assert [c["index"] for c in candidates] == [0, 1, 2]
    assert sum(c["chosen"] for c in candidates) == 1
    chosen = next(c for c in candidates if c["chosen"])
    assert summary["plausibility"]["verdict"] == chosen["verdict"] in ("plausible", "implausible")
    assert summary["plausibility"]["reasons"] == chosen["reasons"]
    if any(c["verdict"] == "plausible" for c in candidates):
        assert chosen["verdict"] == "plausible"
    assert summary["finishing"] is True
    sequence = HOISequence.load_npz(out / "sequence.npz")
    assert len(sequence.metadata["candidates"]) == 3 and sequence.metadata["finishing"]["phases"] is not None
    printed = capsys.readouterr().out
    assert "candidates plausible" in printed
    rule = chosen["text_compliance"]  # the text's rule is printed too: plausible is not "did what was asked"
    assert rule["interaction"] == "lift_put_down"
    followed = sum(c["text_compliance"]["passed"] for c in candidates)
    assert (f"text rule (lift_put_down): {'followed' if rule['passed'] else 'NOT followed'} "
            f"({followed} of 3 candidates follow it)\n  - {rule['reason']}") in printed


@pytest.mark.parametrize("height", ["0.1", "1.5", "nan", "high"])
def test_support_height_out_of_range_is_one_line_error(tmp_path, capsys, height):
    with pytest.raises(SystemExit) as exit_info:  # argparse's usage error, before any model loads
        main(["generate", "put the box on the shelf", "--object", str(BOX), "--out", str(tmp_path / "o"), *FAST,
              "--support-height", height])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--support-height" in err and "Traceback" not in err


def test_candidates_out_of_range_is_one_line_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:  # argparse's usage error
        main(["generate", "lift the box", "--object", str(BOX), "--out", str(tmp_path / "o"), *FAST,
              "--candidates", "17"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "candidates" in err and "Traceback" not in err
