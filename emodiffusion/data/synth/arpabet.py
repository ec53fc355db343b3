"""The phone set of Festival and flite (US English: Festival's ``radio`` set, flite's CMU set,
both ARPAbet in lower case) -> the IPA names the viseme table reads (``visemes.phoneme_segments``).

Going through IPA keeps one home for the viseme classes and their glides: a diphthong such
as ``ay`` becomes ``aɪ`` and glides from AA to IY exactly as eSpeak's ``aɪ`` does. A phone not in
the table raises: a dropped phone would leave the mouth closed or open where the voice is not.
"""

from __future__ import annotations

from emodiffusion.data.synth.visemes import UnknownPhonemeError, phoneme_segments

# '' is silence (the performer's pause).
ARPABET_IPA: dict[str, str] = {
    # pauses: Festival pau / h# / brth, flite pau / ssil
    "pau": "", "h#": "", "brth": "", "ssil": "", "sil": "",
    # vowels
    "aa": "ɑ", "ae": "æ", "ah": "ʌ", "ao": "ɔ", "aw": "aʊ", "ax": "ə", "axr": "ɚ", "ay": "aɪ",
    "eh": "ɛ", "er": "ɜɹ", "ey": "eɪ", "ih": "ɪ", "ix": "ɨ", "iy": "i", "ow": "oʊ", "oy": "ɔɪ",
    "uh": "ʊ", "uw": "u",
    # consonants
    "b": "b", "ch": "tʃ", "d": "d", "dh": "ð", "dx": "ɾ", "el": "l", "em": "m", "en": "n",
    "f": "f", "g": "ɡ", "hh": "h", "hv": "ɦ", "jh": "dʒ", "k": "k", "l": "l", "m": "m", "n": "n",
    "ng": "ŋ", "nx": "n", "p": "p", "r": "ɹ", "s": "s", "sh": "ʃ", "t": "t", "th": "θ", "v": "v",
    "w": "w", "y": "j", "z": "z", "zh": "ʒ",
}

# Checked once on import: every IPA name above must have viseme classes.
for _name, _ipa in ARPABET_IPA.items():
    phoneme_segments(_ipa)


def phone_ipa(engine: str, name: str) -> str:
    """The IPA name of ``engine``'s phone ``name`` (stress digits, as in CMU ``ah0``, ignored)."""
    key = name.lower().rstrip("012")
    if key not in ARPABET_IPA:
        raise UnknownPhonemeError(f"{engine} phone {name!r} has no viseme mapping in "
                                  f"emodiffusion/data/synth/arpabet.py (known: {', '.join(sorted(ARPABET_IPA))})")
    return ARPABET_IPA[key]


def mapping_table() -> list[tuple[str, str, str]]:
    """(phone, IPA, viseme classes with shares) for docs/performer.md."""
    rows = []
    for name, ipa in ARPABET_IPA.items():
        segs = phoneme_segments(ipa)
        rows.append((name, ipa or "(pause)", " + ".join(v if s == 1.0 else f"{v} {s:.1f}" for v, s in segs)))
    return rows
