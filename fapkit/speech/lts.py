"""Letter-to-sound: an ARPAbet pronunciation for an English word the dictionary lacks.

fapkit's own small rule set (no G2P package: the ones with a permissive licence either fetch
their model or tagger from a hub on first use, or bring torch; a talking head needs the mouth
shapes of a name or a made-up word, not its exact stress). The rules are the common English
spelling patterns: a left-to-right scan that takes the longest grapheme matching at each
position (``_RULES``), with a few context rules (soft ``c``/``g`` before ``e i y``, ``s``
between vowels voiced, a vowel made long by a final silent ``e``, ``y`` a vowel after a
consonant, silent initial ``k``/``w``/``g`` before ``n``/``r``). Phones are the 39 of the
CMU dictionary that pocketsphinx's US English model knows, lower case.
"""
from __future__ import annotations

import unicodedata

from ..errors import FapkitError

_VOWELS = set("aeiouy")
_LONG = {"a": ["ey"], "e": ["iy"], "i": ["ay"], "o": ["ow"], "u": ["uw"], "y": ["ay"]}
_SHORT = {"a": ["ae"], "e": ["eh"], "i": ["ih"], "o": ["aa"], "u": ["ah"]}

# Graphemes of more than one letter, longest first within a length (scanned longest first).
_RULES = {
    "tion": ["sh", "ah", "n"], "sion": ["zh", "ah", "n"], "ough": ["ao"], "augh": ["ao"],
    "eigh": ["ey"], "tch": ["ch"], "dge": ["jh"], "igh": ["ay"], "sch": ["s", "k"],
    "que": ["k"], "ture": ["ch", "er"], "cial": ["sh", "ah", "l"], "tial": ["sh", "ah", "l"],
    "ph": ["f"], "sh": ["sh"], "ch": ["ch"], "th": ["th"], "wh": ["w"], "ck": ["k"],
    "ng": ["ng"], "qu": ["k", "w"], "gh": ["g"], "kn": ["n"], "wr": ["r"], "mb": ["m"],
    "ee": ["iy"], "ea": ["iy"], "oo": ["uw"], "ou": ["aw"], "ow": ["ow"], "oi": ["oy"],
    "oy": ["oy"], "ai": ["ey"], "ay": ["ey"], "au": ["ao"], "aw": ["ao"], "ei": ["ey"],
    "ey": ["iy"], "ie": ["iy"], "ue": ["uw"], "ui": ["uw"], "oa": ["ow"], "ew": ["uw"],
    "er": ["er"], "ir": ["er"], "ur": ["er"], "ar": ["aa", "r"], "or": ["ao", "r"],
}
_MAXLEN = max(len(k) for k in _RULES)
_SINGLE = {"b": ["b"], "d": ["d"], "f": ["f"], "h": ["hh"], "j": ["jh"], "k": ["k"],
           "l": ["l"], "m": ["m"], "n": ["n"], "p": ["p"], "r": ["r"], "t": ["t"], "v": ["v"],
           "w": ["w"], "z": ["z"], "q": ["k"]}


# Latin letters that NFKD does not split into a-z plus an accent.
_LATIN_EXTRA = {"ß": "ss", "æ": "ae", "œ": "oe", "ø": "o", "ł": "l", "đ": "d", "þ": "th",
                "ð": "th", "ı": "i"}


def letters(word: str) -> str:
    """The word's letters a-z (accents stripped, apostrophes and hyphens dropped).

    Raises
    ------
    FapkitError
        The word has letters outside the Latin alphabet (another script), naming it.
    """
    base = unicodedata.normalize("NFKD", word.lower())
    out = []
    for ch in base:
        if "a" <= ch <= "z":
            out.append(ch)
        elif ch in _LATIN_EXTRA:
            out.append(_LATIN_EXTRA[ch])
        elif unicodedata.category(ch).startswith("L") and not unicodedata.name(ch, "").startswith("LATIN"):
            raise FapkitError(f"word {word!r} is not written in Latin letters; the letter-to-sound "
                              "rules and the acoustic model are US English")
    return "".join(out)


def spell(word: str) -> list:
    """ARPAbet phones (lower case, no stress) of an English word by fapkit's spelling rules.

    Parameters
    ----------
    word : str

    Returns
    -------
    list of str
        At least one phone.

    Raises
    ------
    FapkitError
        No letters a-z in the word.

    Examples
    --------
    >>> spell("fapkit")
    ['f', 'ae', 'p', 'k', 'ih', 't']
    """
    w = letters(word)
    if not w:
        raise FapkitError(f"word {word!r} has no letters to spell")
    out, i, n = [], 0, len(w)
    while i < n:
        # silent initial letters: kn-, wr-, gn-, ps-
        if i == 0 and n > 2 and w[:2] in ("kn", "gn", "wr", "ps"):
            out += {"kn": ["n"], "gn": ["n"], "wr": ["r"], "ps": ["s"]}[w[:2]]
            i = 2
            continue
        for L in range(min(_MAXLEN, n - i), 1, -1):
            g = w[i:i + L]
            if g in _RULES and not (g == "gh" and i > 0):
                out += _RULES[g]
                i += L
                break
            if g == "gh" and i > 0:          # gh after a vowel is silent (night, though)
                i += 2
                break
        else:
            out += _letter(w, i)
            i += 1
    # doubled letters give one sound (ll, ss, tt ...)
    dedup = [p for k, p in enumerate(out) if k == 0 or p != out[k - 1] or p in ("iy", "uw")]
    return dedup or ["ah"]


def _letter(w: str, i: int) -> list:
    c, n = w[i], len(w)
    nxt = w[i + 1] if i + 1 < n else ""
    prev = w[i - 1] if i > 0 else ""
    if c == "e" and i == n - 1 and n > 2:
        return []                                   # final silent e
    if c in "aeiou":
        # a vowel before one consonant and a final e is long (make, time, note)
        if i + 2 == n - 1 and w[-1] == "e" and w[i + 1] not in _VOWELS:
            return list(_LONG[c])
        if i == n - 1 and c in "aio" and n > 1:
            return list(_LONG[c]) if c != "a" else ["ah"]
        return list(_SHORT[c])
    if c == "y":
        if i == 0:
            return ["y"]
        if prev and prev not in _VOWELS:
            return ["ay"] if (i == n - 1 and n <= 3) else (["iy"] if i == n - 1 else ["ih"])
        return []                                   # ay/ey/oy are digraph rules
    if c == "c":
        return ["s"] if nxt in ("e", "i", "y") else ["k"]
    if c == "g":
        return ["jh"] if nxt in ("e", "i", "y") and i + 1 < n - 1 else ["g"]
    if c == "s":
        return ["z"] if prev in _VOWELS and nxt in _VOWELS else ["s"]
    if c == "x":
        return ["z"] if i == 0 else ["k", "s"]
    return list(_SINGLE.get(c, []))
