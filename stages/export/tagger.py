"""Caption tokens ``word/POS`` as HumanML3D's ``texts/<id>.txt`` carry them.

Two backends, chosen by ``backend`` ("auto" picks the first that is available):

* ``spacy``: HumanML3D's ``text_process.py`` rules (EricGuo5513/HumanML3D, legacy/text_process.py;
  shared/docs/humanml3d_t2mgpt.md §4.4) on spaCy's ``en_core_web_sm``: hyphens removed, tokens whose
  text is not alphabetic dropped, NOUN and VERB replaced by their lemma unless the word is exactly
  ``left``, POS = the coarse ``token.pos_``. No lowercasing (the reference does none). The model
  is not installed in this project's environment; spaCy is imported lazily.
* ``fallback``: deterministic, no dependency, close to spaCy on typical motion captions:

  1. hyphens removed, lowercased, clitics ``n't 's 're 've 'll 'd 'm`` cut off (spaCy splits them
     into non-alphabetic tokens that the rules drop), then runs of letters and digits; a run that
     is not purely alphabetic (``90``, ``3times``) is dropped.
  2. POS: the closed-class lexicon ``LEXICON`` (DET, PRON, ADP, CCONJ, SCONJ, AUX, PART, NUM, ADV,
     ADJ; possessives such as ``his``/``her`` are DET, as in HumanML3D's README example); ``to``
     is PART before a known verb, else ADP; ``DIRECTIONS`` (left, right, back, clockwise, ...) are
     ADJ before a noun or a verb form, NOUN after a determiner, else ADV; a known verb form (``VERBS``, ``IRREGULAR_VERBS``,
     their ``-s`` forms) is NOUN after DET/ADJ/NUM/VERB or a preposition other than ``to``, else
     VERB;
     then suffixes: ``-ing``/``-ed`` VERB (``NOT_VERB_FORMS`` excepted), ``-ly`` ADV
     (``LY_EXCEPTIONS`` excepted), ``-ward(s)`` ADV, ``-ful -ous -ive -able -ible -less -ish``
     ADJ; anything else NOUN.
  3. Lemmas for NOUN and VERB (never for ``left``): ``IRREGULAR_NOUNS`` / ``IRREGULAR_VERBS``
     first; plural ``-ies`` -> ``-y``, ``-ches -shes -sses -xes -zzes`` -> drop ``es``, other
     ``-s`` dropped (not after ``s``, ``u``, ``i``); verb ``-s`` likewise (``-oes`` -> drop
     ``es``); ``-ied`` -> ``-y``; ``-ing``/``-ed``: the first of stem, stem + ``e``, undoubled stem
     that is a known verb, else stem + ``e`` when the stem ends like ``juggl``/``rotat``/``mov``/
     ``danc``, else the undoubled stem (``stepp`` -> ``step``), else the stem.

``tagger_name()`` names the active backend and version; record it with an export.
"""

from __future__ import annotations

import functools
import re

SPACY_MODEL = "en_core_web_sm"
FALLBACK_VERSION = "1"
BACKENDS = ("auto", "spacy", "fallback")

# -- fallback lexicons --------------------------------------------------------------------------
_CLOSED = {
    "DET": "a an the this that these those his her their its my your our some any each every no another "
           "both either neither all such what whatever which",
    "PRON": "i me you he him she it we us they them myself yourself himself herself itself ourselves "
            "themselves someone somebody something anyone anybody anything everyone everybody everything "
            "nobody nothing who whom whoever mine yours hers ours theirs",
    "ADP": "with in on at from of by for into onto over under around across through toward towards behind "
           "above below along against between among beside besides near about after before during like "
           "upon via without within past beneath underneath throughout inside outside up down off out",
    "CCONJ": "and or but nor yet plus",
    "SCONJ": "while as if because until whether though although since unless than",
    "AUX": "is are was were be been being am has have had does do did can could will would shall should "
           "may might must ca wo",
    "PART": "not",
    "NUM": "one two three four five six seven eight nine ten eleven twelve thirteen fourteen fifteen "
           "sixteen seventeen eighteen nineteen twenty thirty forty fifty sixty seventy eighty ninety "
           "hundred thousand",
    "ADV": "then again forward forwards backward backwards away together here there very also just "
           "still almost quite really too so now once twice sideways apart aside ahead afterwards later first even only instead rather maybe perhaps "
           "far enough how where when why never always often",
    "ADJ": "other same few several many much more most less least next last big small large little long "
           "short high low slow fast quick wide narrow full half whole different similar ready upright "
           "straight",
}
LEXICON: dict[str, str] = {word: pos for pos, words in _CLOSED.items() for word in words.split()}
LEXICON["to"] = "ADP"  # PART before a verb (see _fallback_tokens)
# ADJ before a noun or a verb form ("left leg", "left kick", "a clockwise spin"), NOUN after a
# determiner ("to the left", "his back"), else ADV ("turns right", "walks back", "spins clockwise").
DIRECTIONS = frozenset({"left", "right", "back", "clockwise", "counterclockwise", "anticlockwise"})

VERBS = frozenset("""
walk run jump kick turn step stand sit lie lay lean bend raise lift lower wave swing spin twist move
hold put place pick throw catch push pull hop skip dance crawl climb squat crouch kneel stretch shake
reach touch grab clap punch hit stomp march jog sprint rotate roll flip fall trip stumble slide shuffle
pace pivot tilt nod look point stop start begin continue keep go come get make take bring carry drag
drop rise balance wobble sway rock bounce lunge pause wait wipe scratch rub brush pat tap knock open
close drink eat sweep mop stir pour paint wash cross extend flex fold unfold bow salute play swim fly
float leap dodge duck block strike swat shoot toss juggle circle cartwheel stagger limp tiptoe skate
ski squeeze shrug cover use try seem appear need want add perform do repeat return face give dive
drive arrive leave receive live
""".split())
IRREGULAR_VERBS: dict[str, str] = {
    "ran": "run", "running": "run", "sat": "sit", "stood": "stand", "took": "take", "taken": "take",
    "threw": "throw", "thrown": "throw", "fell": "fall", "fallen": "fall", "went": "go", "gone": "go",
    "goes": "go", "got": "get", "gotten": "get", "came": "come", "began": "begin", "begun": "begin",
    "bent": "bend", "held": "hold", "swung": "swing", "spun": "spin", "knelt": "kneel", "led": "lead",
    "made": "make", "caught": "catch", "brought": "bring", "struck": "strike", "rose": "rise",
    "risen": "rise", "drew": "draw", "drawn": "draw", "flew": "fly", "flown": "fly", "shook": "shake",
    "shaken": "shake", "sprang": "spring", "leapt": "leap", "laid": "lay", "hung": "hang", "slid": "slide",
    "stuck": "stick", "swept": "sweep", "kept": "keep", "felt": "feel", "saw": "see", "seen": "see",
    "wore": "wear", "worn": "wear", "dug": "dig", "hid": "hide", "broke": "break", "broken": "break",
    "ate": "eat", "eaten": "eat", "drank": "drink", "gave": "give", "given": "give", "rode": "ride",
    "swam": "swim", "met": "meet", "said": "say", "told": "tell", "lying": "lie", "tying": "tie",
    "dying": "die", "lies": "lie", "ties": "tie", "dies": "die", "lied": "lie", "tied": "tie", "died": "die",
}
IRREGULAR_NOUNS: dict[str, str] = {
    "feet": "foot", "teeth": "tooth", "men": "man", "women": "woman", "children": "child", "mice": "mouse",
    "geese": "goose", "halves": "half", "knives": "knife", "shelves": "shelf", "wolves": "wolf",
    "lives": "life",
}
# Words the -ing / -ed rule must not take for verb forms.
NOT_VERB_FORMS = frozenset("""
thing something anything nothing everything ring king wing sing string spring sting sling ceiling
morning evening building bed red shed sled speed seed hundred naked sacred wicked
""".split())
# Words ending in -ly that are not adverbs: (POS).
LY_EXCEPTIONS: dict[str, str] = {
    "belly": "NOUN", "family": "NOUN", "rally": "NOUN", "jelly": "NOUN", "ally": "NOUN", "fly": "VERB",
    "friendly": "ADJ", "ugly": "ADJ", "silly": "ADJ", "lonely": "ADJ", "lovely": "ADJ", "likely": "ADJ",
    "elderly": "ADJ", "holy": "ADJ", "early": "ADV", "only": "ADV",
}
_ADJ_SUFFIXES = ("ful", "ous", "ive", "able", "ible", "less", "ish")
_CLITIC = re.compile(r"(?:n['\u2019]t|['\u2019](?:s|re|ve|ll|d|m))\b")
_RUN = re.compile(r"[^\W_]+")
_VOWELS = set("aeiou")


# -- lemmas -------------------------------------------------------------------------------------
def _strip_s(word: str, verb: bool) -> str:
    if word.endswith("ies") and len(word) > 4:
        return word[:-3] + "y"
    if word.endswith(("ches", "shes", "sses", "xes", "zzes")) or (verb and word.endswith("oes")):
        return word[:-2]
    if word.endswith("s") and not word.endswith(("ss", "us", "is")) and len(word) > 2:
        return word[:-1]
    return word


def _needs_e(stem: str) -> bool:
    """Stems whose verb ends in a silent e: juggl(e), rotat(e), mov(e), danc(e), dodg(e), pars(e)."""
    if len(stem) < 2:
        return False
    last, before = stem[-1], stem[-2]
    if last == "l" and before not in _VOWELS and before != "l":
        return True
    if last in "vu" or stem.endswith(("iz", "dg", "nc", "rc")):
        return True
    if stem.endswith("at") and len(stem) > 2 and stem[-3] not in _VOWELS:
        return True
    return last == "s" and before not in _VOWELS and before != "s"


def _undouble(stem: str) -> str:
    if len(stem) > 2 and stem[-1] == stem[-2] and stem[-1] not in _VOWELS and stem[-1] not in "lszf":
        return stem[:-1]
    return stem


def _verb_lemma(word: str) -> str:
    if word in IRREGULAR_VERBS:
        return IRREGULAR_VERBS[word]
    if word in VERBS:
        return word
    if word.endswith("ied") and len(word) > 4:
        return word[:-3] + "y"
    for suffix in ("ing", "ed"):
        if word.endswith(suffix) and len(word) > len(suffix) + 1:
            stem = word[: -len(suffix)]
            for candidate in (stem, stem + "e", _undouble(stem)):
                if candidate in VERBS:
                    return candidate
            if _needs_e(stem):
                return stem + "e"
            return _undouble(stem)
    return _strip_s(word, verb=True)


def _noun_lemma(word: str) -> str:
    return IRREGULAR_NOUNS.get(word) or _strip_s(word, verb=False)


# -- fallback tagger ----------------------------------------------------------------------------
def _words(text: str) -> list[str]:
    text = _CLITIC.sub(" ", text.replace("-", "").lower())
    return [run for run in _RUN.findall(text) if run.isalpha()]


def _is_verb_form(word: str) -> bool:
    """A known verb in base, irregular or -s form (these may also be nouns: "a kick", "his kicks")."""
    return word in VERBS or word in IRREGULAR_VERBS or (word.endswith("s") and _strip_s(word, True) in VERBS)


def _lexical_pos(word: str) -> str | None:
    """The POS that does not depend on neighbours, or None for a known verb form (context decides)."""
    if word in LEXICON:
        return LEXICON[word]
    if _is_verb_form(word):
        return None
    if word in LY_EXCEPTIONS:
        return LY_EXCEPTIONS[word]
    if word not in NOT_VERB_FORMS and len(word) >= 5 and word.endswith(("ing", "ed")):
        return "VERB"
    if word.endswith("ly"):
        return "ADV"
    if word.endswith(("ward", "wards")):
        return "ADV"
    if word.endswith(_ADJ_SUFFIXES) and len(word) > 5:
        return "ADJ"
    return "NOUN"


def _fallback_tokens(text: str) -> list[str]:
    words = _words(text)
    lexical = [_lexical_pos(w) for w in words]
    tags: list[str] = []
    for i, word in enumerate(words):
        prev = tags[i - 1] if i else None
        nxt = lexical[i + 1] if i + 1 < len(words) else "END"
        if word == "to":
            tag = "PART" if nxt is None else "ADP"
        elif word in DIRECTIONS:
            tag = "ADJ" if nxt in (None, "NOUN") else ("NOUN" if prev == "DET" else "ADV")
        elif lexical[i] is None:
            after_preposition = prev == "ADP" and words[i - 1] != "to"
            tag = "NOUN" if prev in ("DET", "ADJ", "NUM", "VERB") or after_preposition else "VERB"
        else:
            tag = lexical[i]
        tags.append(tag)
    out = []
    for word, tag in zip(words, tags):
        if word != "left" and tag == "VERB":
            word = _verb_lemma(word)
        elif word != "left" and tag == "NOUN":
            word = _noun_lemma(word)
        out.append(f"{word}/{tag}")
    return out


# -- spaCy --------------------------------------------------------------------------------------
@functools.lru_cache(maxsize=1)
def _spacy_nlp():
    """spaCy's ``en_core_web_sm`` pipeline, or None when spaCy or the model is not installed."""
    try:
        import spacy
    except ImportError:
        return None
    try:
        return spacy.load(SPACY_MODEL)
    except OSError:  # spaCy raises OSError (E050) when the model package is absent
        return None


def _spacy_tokens(nlp, text: str) -> list[str]:
    out = []
    for token in nlp(text.replace("-", "")):
        word = token.text
        if not word.isalpha():
            continue
        if token.pos_ in ("NOUN", "VERB") and word != "left":
            word = token.lemma_
        out.append(f"{word}/{token.pos_}")
    return out


def _backend(backend: str) -> str:
    if backend not in BACKENDS:
        raise ValueError(f"tagger backend must be one of {', '.join(BACKENDS)}, got {backend!r}")
    if backend == "spacy" and _spacy_nlp() is None:
        raise RuntimeError(f"tagger backend 'spacy' needs spaCy and its {SPACY_MODEL} model, which are not installed")
    if backend == "auto":
        return "spacy" if _spacy_nlp() is not None else "fallback"
    return backend


def tagger_name(backend: str = "auto") -> str:
    """The backend ``tokenize_caption`` uses, with versions: ``spacy-3.7.2/en_core_web_sm-3.7.1``
    or ``fallback-1``."""
    if _backend(backend) == "spacy":
        import spacy

        nlp = _spacy_nlp()
        return f"spacy-{spacy.__version__}/{SPACY_MODEL}-{nlp.meta.get('version', '?')}"
    return f"fallback-{FALLBACK_VERSION}"


def tokenize_caption(text: str, backend: str = "auto") -> list[str]:
    """``word/POS`` tokens of a caption (see the module docstring for both backends)."""
    if not isinstance(text, str):
        raise TypeError(f"tokenize_caption: caption must be a str, got {type(text).__name__}")
    if _backend(backend) == "spacy":
        return _spacy_tokens(_spacy_nlp(), text)
    return _fallback_tokens(text)


__all__ = ["tokenize_caption", "tagger_name", "LEXICON", "VERBS", "IRREGULAR_VERBS", "IRREGULAR_NOUNS",
           "SPACY_MODEL", "BACKENDS"]
