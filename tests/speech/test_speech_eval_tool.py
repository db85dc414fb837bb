"""tools/eval_speech.py (real sets) and tools/make_eval_conditions.py: the pure helpers."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from fapkit import spec
from fapkit.stream import FapSequence

TOOLS = Path(__file__).resolve().parents[2] / "tools"
sys.path.insert(0, str(TOOLS))
import eval_speech as ev  # noqa: E402
import make_eval_conditions as mec  # noqa: E402
import make_eval_sets as mes  # noqa: E402


def test_keep_runs_drops_short_runs_only():
    m = np.array([1, 1, 0, 1, 1, 1, 1, 1, 0, 1], bool)
    assert ev.keep_runs(m, 5).tolist() == [0, 0, 0, 1, 1, 1, 1, 1, 0, 0]
    assert ev.keep_runs(m, 1).tolist() == m.tolist()


def test_pauses_from_phones_takes_silences_of_150_ms_or_more():
    times = (np.arange(30) + 0.5) / 30
    phones = [(0.0, 0.2, "pau"), (0.2, 0.5, "aa"), (0.5, 0.6, "sil"), (0.6, 0.8, "m"),
              (0.8, 1.0, "pau")]
    p = ev.pauses_from_phones(phones, times)
    assert p[:6].all() and not p[6:24].any() and p[24:].all()   # the 100 ms 'sil' is too short


def test_pauses_from_turns_need_a_gap_between_turns_and_low_energy():
    times = (np.arange(90) + 0.5) / 30                     # 3 s
    db = np.full(90, -30.0)
    db[30:60] = -60.0                                       # quiet between 1 s and 2 s
    db[50:53] = -30.0                                       # a loud event in the gap
    pause, speech = ev.pauses_from_turns([[0.0, 0.9, "A"], [2.1, 3.0, "B"]], db, times)
    # gap 0.9-2.1 widened by 0.1 s -> 1.0-2.0; the loud event splits it; runs >= 5 frames
    assert pause[30:50].all() and not pause[50:53].any() and pause[53:60].all()
    assert not pause[:30].any() and not pause[60:].any()
    assert speech[:27].all() and not speech[30:60].any()


def test_pauses_from_energy_are_30_db_under_the_loud_frames():
    db = np.concatenate([np.full(40, -20.0), np.full(10, -70.0), np.full(3, -70.0),
                         np.full(2, -20.0), np.full(4, -70.0)])
    pause, speech = ev.pauses_from_energy(db)
    assert pause[40:53].all() and not pause[53:].any()     # a 4-frame quiet run is too short
    assert speech[:40].all() and not speech[40:53].any()


def test_parse_set_and_fit_to():
    assert ev.parse_set("/no/such/dir:test") == (Path("/no/such/dir"), "test")
    assert ev.parse_set("/no/such/dir") == (Path("/no/such/dir"), None)
    a = np.arange(6).reshape(3, 2)
    assert ev.fit_to(a, 2).tolist() == [[0, 1], [2, 3]]
    assert ev.fit_to(a, 5).tolist() == [[0, 1], [2, 3], [4, 5], [4, 5], [4, 5]]


def _seq(jaw, vis=None):
    seq = FapSequence.from_tracks({"open_jaw": np.asarray(jaw, np.int64)}, 30.0)
    if vis is not None:
        seq.mask[:, 0] = True
        seq.viseme[:, 0] = vis
    return seq


def test_sequence_frames_holds_values_and_visemes():
    seq = _seq([0, 100, 200], vis=[3, 4, 5])
    seq.mask[1, 0] = False
    held, vis = ev.sequence_frames(seq, 4)
    assert held[:, spec.fap("open_jaw").index].tolist() == [0, 100, 200, 200]
    assert vis.tolist() == [3, 3, 5, 5]
    assert ev.sequence_frames(_seq([1, 2]), 2)[1] is None


class _Gap:
    """Stands in for LipGap: the gap is open_jaw / 100."""
    neutral = 0.0

    def __call__(self, values, viseme):
        return values[spec.fap("open_jaw").index] / 100.0


def _clip(jaw_ref_faps, phones, silent):
    n = len(jaw_ref_faps)
    times = (np.arange(n) + 0.5) / 30
    tg = {"fap": (np.asarray(jaw_ref_faps, float) / ev.SCALE[0])[:, None].repeat(5, 1),
          "viseme": np.where(silent, 0, 1).astype(np.int8), "silent": np.asarray(silent)}
    return {"id": "c", "n": n, "times": times, "phones": phones, "tg": tg,
            "pause": ev.pauses_from_phones(phones, times), "speech": ~np.asarray(silent)}


def test_clip_scores_counts_quiet_pauses_and_closed_bilabials():
    # 0-0.2 s pause, 0.2-0.4 s 'aa', 0.4-0.5 s 'm', 0.5-1.0 s 'aa'
    phones = [(0.0, 0.2, "pau"), (0.2, 0.4, "aa"), (0.4, 0.5, "m"), (0.5, 1.0, "aa")]
    silent = np.zeros(30, bool)
    silent[:6] = True
    ref = np.where(silent, 0, 300)
    ref[12:15] = 0
    est = ref.copy()
    est[0] = 100                       # one pause frame left open (> 5 % of the 300 peak)
    est[13] = 20                       # the /m/ centre nearly closed: 20/300 < 20 % of P95 gap
    s = ev.clip_scores(_clip(ref, phones, silent), _seq(est, vis=np.where(silent, 0, 1)), _Gap())
    assert (s["pause_quiet"], s["pause_n"]) == (5, 6)
    assert (s["bilabial_closed"], s["bilabial_n"]) == (1, 1)
    assert (s["other_closed"], s["other_n"]) == (0, 2)      # the two 'aa' stay open
    assert s["vis_ok"] == 30 and s["vis_speech_ok"] == s["vis_speech_n"] == 24
    assert s["r"] > 0.9
    est[13] = 150                      # half open at the /m/ centre
    s = ev.clip_scores(_clip(ref, phones, silent), _seq(est), _Gap())
    assert s["bilabial_closed"] == 0 and "vis_ok" not in s
    m = ev.set_scores([s, s])
    assert m["clips"] == 2 and m["bilabial"] == (0, 2) and m["pause"] == (10, 12)
    est[8] = 10                        # the first 'aa' (0.2-0.4 s, centre frame 9) ...
    est[9] = 10                        # ... closed at its centre: a closure where there is none
    s = ev.clip_scores(_clip(ref, phones, silent), _seq(est), _Gap())
    assert (s["other_closed"], s["other_n"]) == (1, 2)


def test_load_real_set_reads_labelled_and_turn_sets(tmp_path):
    import soundfile as sf
    x = np.zeros(16000, np.float32)
    x[4000:12000] = 0.3 * np.sin(np.arange(8000) * 0.3)
    sf.write(tmp_path / "a.wav", x, 16000, subtype="PCM_16")
    sf.write(tmp_path / "b.wav", x, 16000, subtype="PCM_16")
    (tmp_path / "a.segs").write_text("#\n0.25 100 pau\n0.75 100 aa\n1.0 100 pau\n")
    (tmp_path / "corpus.json").write_text(json.dumps([
        {"id": "a", "split": "test", "text": "ah"},
        {"id": "b", "split": "other", "turns": [[0.4, 0.75, "S"]]}]))
    clips = ev.load_real_set(tmp_path)
    assert [("tg" in c) for c in clips] == [True, False]
    assert clips[0]["pause"][:7].all() and not clips[0]["pause"][8:22].any()
    # widened turn 0.3-0.85 s; the sound from 0.25 s is too loud for a pause
    assert clips[1]["pause"][:7].all() and not clips[1]["pause"][7:25].any()
    assert clips[1]["speech"][13:21].all() and not clips[1]["speech"][:12].any()
    assert [c["id"] for c in ev.load_real_set(tmp_path, "test")] == ["a"]
    assert [c["id"] for c in ev.load_real_set(tmp_path, "text=ah")] == ["a"]


def test_conditions_levels_noise_and_codec_realignment():
    rng = np.random.default_rng(0)
    x = np.zeros(16000)
    x[4000:12000] = 0.5 * np.sin(np.arange(8000) * 2 * np.pi * 200 / 16000)
    assert np.max(np.abs(mec.apply("level-20", x, rng))) == pytest.approx(0.1)
    y = mec.apply("noise26", x, rng)
    assert mec.dbfs(y[:4000]) == pytest.approx(-26.0, abs=0.5)      # the noise in the pause
    assert mec.dbfs(mec.pink_noise(32000, rng)) == pytest.approx(0.0, abs=1e-9)
    shifted = np.concatenate([np.zeros(37), x])[:16000]
    z, lag = mec.realign(x, shifted)
    assert lag == 37 and np.allclose(z[:-37], x[:-37])
    rir = mec.exp_rir(rng)
    assert rir[0] == 1.0 and np.sum(rir[1:] ** 2) == pytest.approx(1.0)      # DRR 0 dB


def test_mfa_transcripts_drop_markup_and_read_textgrid_words(tmp_path):
    assert mes.clean_transcript("I'm saying [adif] bunch <VOCNOISE> Yeah.") == \
        "i'm saying bunch yeah"
    tg = tmp_path / "t.TextGrid"
    tg.write_text('File type = "ooTextFile"\nObject class = "TextGrid"\n\n0\n1\n<exists>\n2\n'
                  '"IntervalTier"\n"words"\n0\n1\n1\n0\n1\n"montreal forced"\n'
                  '"IntervalTier"\n"phones"\n0\n1\n1\n0\n1\n"m"\n')
    assert mes.textgrid_words(tg) == "montreal forced"


def test_real_main_scores_the_phonetic_methods_with_and_without_text(tmp_path, monkeypatch, capsys):
    import types

    import soundfile as sf
    x = np.zeros(16000, np.float32)
    x[4000:12000] = 0.3 * np.sin(np.arange(8000) * 0.3)
    sf.write(tmp_path / "a.wav", x, 16000, subtype="PCM_16")
    (tmp_path / "a.segs").write_text("#\n0.25 100 pau\n0.5 100 aa\n0.6 100 m\n0.75 100 aa\n"
                                     "1.0 100 pau\n")
    (tmp_path / "corpus.json").write_text(json.dumps([{"id": "a", "split": "test", "text": "ma"}]))
    seen = []

    def phonetic_to_fap(samples, rate, *, fps=30.0, text=None):
        seen.append(text)
        n = int(len(samples) / rate * fps)
        t = (np.arange(n) + 0.5) / fps
        jaw = np.where((t > 0.25) & (t < 0.75) & ~((t > 0.5) & (t < 0.6)), 300, 0)
        return FapSequence.from_tracks({"open_jaw": jaw.astype(np.int64)}, fps)

    fake = types.ModuleType("fapkit.speech.phonetic")
    fake.phonetic_to_fap = phonetic_to_fap
    monkeypatch.setitem(sys.modules, "fapkit.speech.phonetic", fake)
    out = tmp_path / "r.json"
    ev.real_main([str(tmp_path)], ["phonetic", "phonetic+text"], ["default"], None, 1, out)
    assert seen == [None, "ma"]
    res = json.loads(out.read_text())
    for label in ("phonetic", "phonetic+text"):
        m = res[f"{tmp_path.name} | {label}"]
        assert m["pause"] == [m["pause"][1], m["pause"][1]] and m["pause"][1] > 0
        assert m["bilabial"] == [1, 1] and m["r_mean"] > 0.8
    assert "| phonetic+text |" in capsys.readouterr().out


def test_textgrid_phone_tier_becomes_arpabet_phones_with_pauses(tmp_path):
    short = tmp_path / "s.TextGrid"
    short.write_text('File type = "ooTextFile"\nObject class = "TextGrid"\n\n0\n1\n<exists>\n2\n'
                     '"IntervalTier"\n"words"\n0\n1\n2\n0\n0.3\n""\n0.3\n1\n"map"\n'
                     '"IntervalTier"\n"phones"\n0\n1\n5\n0\n0.2\n""\n0.2\n0.3\n"sil"\n'
                     '0.3\n0.5\n"M"\n0.5\n0.8\n"AE1"\n0.8\n1\n"spn"\n')
    assert mes.textgrid_words(short) == "map"
    assert mes.textgrid_phones(short) == [(0.0, 0.3, "pau"), (0.3, 0.5, "m"), (0.5, 0.8, "ae"),
                                          (0.8, 1.0, mes.TEXTGRID_VOCAL)]
    long = tmp_path / "l.TextGrid"
    long.write_text('File type = "ooTextFile"\nObject class = "TextGrid"\n\nxmin = 0\nxmax = 1\n'
                    'tiers? <exists>\nsize = 1\nitem []:\n    item [1]:\n        class = '
                    '"IntervalTier"\n        name = "phones"\n        xmin = 0\n        xmax = 1\n'
                    '        intervals: size = 2\n        intervals [1]:\n            xmin = 0\n'
                    '            xmax = 0.4\n            text = "ɑ"\n        intervals [2]:\n'
                    '            xmin = 0.4\n            xmax = 1\n            text = ""\n')
    assert mes.textgrid_tiers(long) == {"phones": [(0.0, 0.4, "ɑ"), (0.4, 1.0, "")]}
    assert mes.textgrid_phones(long) is None                # an IPA tier is not used


def test_conftest_transcripts_are_read_without_running_the_file(tmp_path):
    conftest = tmp_path / "conftest.py"
    conftest.write_text('import sys\nraise SystemExit("must not run")\n\n'
                        '@fixture\ndef reference_transcripts():\n'
                        '    return {"mfa_breaths": "montreal forced aligner", "x": "<hes-a> b"}\n')
    assert mes.conftest_transcripts(conftest) == {"mfa_breaths": "montreal forced aligner",
                                                  "x": "<hes-a> b"}


def test_train_bilabial_labels_frames_from_the_phones_and_takes_the_detector_s_features():
    import train_bilabial as tb
    from fapkit.speech import bilabial
    phones = [(0.0, 0.1, "pau"), (0.1, 0.2, "m"), (0.2, 0.3, "aa"), (0.3, 0.35, "sil")]
    n = 40
    y = tb.frame_classes(phones, n)
    t = (np.arange(n) * bilabial.HOP + bilabial.WIN / 2) / 16000
    assert np.array_equal(y[(t >= 0.1) & (t < 0.2)], np.ones(((t >= 0.1) & (t < 0.2)).sum()))
    assert np.all(y[(t >= 0.2) & (t < 0.3)] == 0)
    assert np.all(y[t < 0.1] == 2) and np.all(y[t >= 0.3] == 2)      # pauses and after the end
    x = np.random.default_rng(0).standard_normal(8000) * 0.1
    r = tb.raw_features(x)
    frames = x[np.arange(bilabial.WIN)[None, :] + bilabial.HOP * np.arange(len(r))[:, None]]
    assert np.allclose(r, bilabial.log_mel(frames))
    assert len(r) == bilabial.n_frames(len(x))
    prior = tb.speech_prior([(r, None)])          # the louder 40 % of frames' mean shape
    assert prior.shape == (bilabial.NMEL,) and np.all(np.isfinite(prior))
