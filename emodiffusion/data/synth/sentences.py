"""Generated sentences: templates x word lists for each language.

Every phrase of a corpus is drawn once, without replacement, from the space of all template
fillings, so no phrase (and so no clip text) can appear in two splits. A phrase is a list of
words; Mandarin words are joined without spaces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# Each language: templates with {slot} fields, and the word list of every slot. The words are
# ready-inflected for the slot (articles, cases, agreement), so any filling is grammatical.
_EN = {
    "templates": [
        "{name} found {obj} {place}",
        "{time} {name} carried {obj}",
        "{name} will paint {obj} {time}",
        "did {name} leave {obj} {place}",
        "{name} and I watched {obj} {time}",
        "{obj} was {place} {time}",
    ],
    "name": ["Maria", "Peter", "Olivia", "Daniel", "Sophie", "Thomas", "Emma", "Lucas", "Nora", "Martin",
             "Grace", "Oscar", "Hannah", "Victor"],
    "obj": ["the old map", "a yellow kite", "the broken clock", "my new bicycle", "the little boat",
            "a basket of apples", "the heavy suitcase", "the silver key", "a bunch of flowers",
            "the wooden chair", "a box of letters", "the red umbrella", "the warm blanket",
            "a jar of honey", "the paper lantern", "the blue guitar"],
    "place": ["near the river", "in the kitchen", "behind the station", "at the market", "on the roof",
              "by the garden wall", "under the bridge", "in the library", "at the harbour",
              "beside the old church", "in the school yard", "on the mountain path"],
    "time": ["this morning", "last night", "on Monday", "after lunch", "before dinner", "at noon",
             "yesterday", "in the summer", "at midnight", "every Sunday"],
}
_DE = {
    "templates": [
        "{name} hat {obj} {place} gefunden",
        "{time} trug {name} {obj}",
        "{name} malt {obj} {time}",
        "hat {name} {obj} {place} vergessen",
        "{name} und ich sahen {obj} {time}",
        "{name} sucht {obj} {place}",
    ],
    "name": ["Anna", "Lukas", "Greta", "Jonas", "Marie", "Felix", "Clara", "Paul", "Lena", "Moritz",
             "Frieda", "Emil", "Ida", "Karl"],
    "obj": ["den alten Schlüssel", "die gelbe Tasche", "das kleine Boot", "den roten Schirm",
            "die warme Decke", "das neue Fahrrad", "den schweren Koffer", "die hölzerne Kiste",
            "das blaue Buch", "den silbernen Ring", "die alte Karte", "das bunte Bild",
            "den langen Brief", "die frische Milch", "das kaputte Radio", "den grünen Apfel"],
    "place": ["am Fluss", "in der Küche", "hinter dem Bahnhof", "auf dem Markt", "im Garten",
              "unter der Brücke", "in der Bibliothek", "am Hafen", "neben der Kirche",
              "auf dem Schulhof", "im Wald", "auf dem Dach"],
    "time": ["heute Morgen", "gestern Abend", "am Montag", "nach dem Essen", "vor dem Frühstück",
             "am Mittag", "letzte Woche", "im Sommer", "um Mitternacht", "jeden Sonntag"],
}
_ES = {
    "templates": [
        "{name} encontró {obj} {place}",
        "{time} {name} llevó {obj}",
        "{name} va a pintar {obj} {time}",
        "de verdad {name} dejó {obj} {place}",
        "{name} y yo miramos {obj} {time}",
        "{name} busca {obj} {place}",
    ],
    "name": ["Lucía", "Mateo", "Carmen", "Diego", "Elena", "Pablo", "Sofía", "Javier", "Marta", "Andrés",
             "Inés", "Rafael", "Paula", "Tomás"],
    "obj": ["el mapa viejo", "la cometa amarilla", "el reloj roto", "la bicicleta nueva", "el barco pequeño",
            "una cesta de manzanas", "la maleta pesada", "la llave de plata", "un ramo de flores",
            "la silla de madera", "una caja de cartas", "el paraguas rojo", "la manta caliente",
            "un tarro de miel", "la guitarra azul", "el sombrero negro"],
    "place": ["cerca del río", "en la cocina", "detrás de la estación", "en el mercado", "en el tejado",
              "junto al muro del jardín", "debajo del puente", "en la biblioteca", "en el puerto",
              "al lado de la iglesia", "en el patio de la escuela", "en el camino de la montaña"],
    "time": ["esta mañana", "anoche", "el lunes", "después de comer", "antes de cenar", "a mediodía",
             "ayer", "en verano", "a medianoche", "cada domingo"],
}
_CMN = {
    "templates": [
        "{name} 在{place} 找到了 {obj}",
        "{time} {name} 带来了 {obj}",
        "{name} {time} 要 画 {obj}",
        "{name} 把{obj} 忘在{place} 了吗",
        "我 和{name} {time} 看见了 {obj}",
        "{name} 在{place} 找 {obj}",
    ],
    "name": ["小明", "丽丽", "王老师", "张伟", "李娜", "小红", "刘洋", "陈静", "赵磊", "孙悦",
             "周杰", "吴芳", "郑浩", "黄蕾"],
    "obj": ["一张旧地图", "一只黄风筝", "那个坏钟", "我的新自行车", "一条小船", "一篮苹果",
            "那个重箱子", "一把银钥匙", "一束鲜花", "那把木椅子", "一盒信", "那把红雨伞",
            "一条暖和的毯子", "一罐蜂蜜", "那盏纸灯笼", "一把蓝吉他"],
    "place": ["河边", "厨房里", "车站后面", "市场上", "屋顶上", "花园墙边", "桥下面", "图书馆里",
              "港口", "老教堂旁边", "学校操场上", "山路上"],
    "time": ["今天早上", "昨天晚上", "星期一", "午饭以后", "晚饭以前", "中午", "昨天", "夏天",
             "半夜", "每个星期天"],
}

LANGUAGES: dict[str, dict] = {"en": _EN, "cmn": _CMN, "es": _ES, "de": _DE}
# Mandarin is written without spaces; the template spaces only separate words.
WORD_JOINER = {"en": " ", "cmn": "", "es": " ", "de": " "}
SENTENCE_END = {"en": ".", "cmn": "。", "es": ".", "de": "."}
QUESTION_END = {"en": "?", "cmn": "？", "es": "?", "de": "?"}


@dataclass(frozen=True)
class Phrase:
    language: str
    words: tuple[str, ...]
    question: bool = False
    final: bool = True    # False: the first part of a split phrase (ends with a comma)
    initial: bool = True  # False: the second part of a split phrase (no capital)
    breaks: tuple[int, ...] = ()  # word indices where a template slot starts (natural cut points)

    @property
    def text(self) -> str:
        body = WORD_JOINER[self.language].join(self.words)
        if self.initial:
            body = body[:1].upper() + body[1:]
            if self.language == "es" and self.question:
                body = "¿" + body
        if not self.final:
            return body + ("，" if self.language == "cmn" else ",")
        end = QUESTION_END if self.question else SENTENCE_END
        return body + end[self.language]

    @property
    def shown_words(self) -> list[str]:
        """The words as written in ``text``: capitalised first word, punctuation on the last."""
        text = self.text
        joiner = WORD_JOINER[self.language]
        if joiner:
            return text.split(joiner)
        # Mandarin: the punctuation goes on the last word.
        return list(self.words[:-1]) + [self.words[-1] + text[-1]]


def split_phrase(phrase: Phrase) -> tuple[Phrase, Phrase]:
    """Cut a phrase at the word boundary nearest its middle (for clips whose emotion changes)."""
    if len(phrase.words) < 2:
        raise ValueError(f"cannot split the one-word phrase {phrase.text!r}")
    middle = len(phrase.words) / 2
    inner = [b for b in phrase.breaks if 0 < b < len(phrase.words)]
    cut = min(inner, key=lambda b: abs(b - middle)) if inner else len(phrase.words) // 2
    first = Phrase(phrase.language, phrase.words[:cut], phrase.question, final=False, initial=True)
    second = Phrase(phrase.language, phrase.words[cut:], phrase.question, final=True, initial=False)
    return first, second


def _slots(template: str) -> list[str]:
    import string

    return [field for _, field, _, _ in string.Formatter().parse(template) if field]


def _check_language(language: str) -> dict:
    if language not in LANGUAGES:
        raise ValueError(f"unknown language {language!r}; the generator knows {', '.join(LANGUAGES)}")
    return LANGUAGES[language]


def phrase_space_size(language: str) -> int:
    """How many distinct phrases the templates of ``language`` can make."""
    spec = _check_language(language)
    return sum(int(np.prod([len(spec[s]) for s in _slots(t)])) for t in spec["templates"])


def phrase_at(language: str, index: int) -> Phrase:
    """The ``index``-th phrase of the language's phrase space (a mixed-radix decoding)."""
    spec = _check_language(language)
    for template in spec["templates"]:
        slots = _slots(template)
        count = int(np.prod([len(spec[s]) for s in slots]))
        if index < count:
            chosen = {}
            for slot in slots:
                index, digit = divmod(index, len(spec[slot]))
                chosen[slot] = spec[slot][digit]
            words: list[str] = []
            breaks: list[int] = []
            for token in template.split():  # a token is one literal word or holds one slot
                if "{" in token and words:
                    breaks.append(len(words))
                words += token.format(**chosen).split()
            question = template.startswith(("did ", "hat ", "de verdad ")) or template.endswith("吗")
            return Phrase(language, tuple(words), question, breaks=tuple(breaks))
        index -= count
    raise IndexError(f"phrase index beyond the {phrase_space_size(language)} phrases of {language!r}")


def draw_phrases(language: str, count: int, rng: np.random.Generator) -> list[Phrase]:
    """``count`` distinct phrases of ``language``, in random order."""
    size = phrase_space_size(language)
    if count > size:
        raise ValueError(f"asked for {count} distinct {language} phrases but the templates make only {size}")
    return [phrase_at(language, int(i)) for i in rng.choice(size, size=count, replace=False)]
