"""Every string Petal writes into a sink, escaped for it: one function per sink (C comments,
C identifiers, XML, HTML, terminal lines, file names), each saying what it guarantees.
Design files are hostile data: no string from one reaches a sink except through here.
"""

from __future__ import annotations

import html
import re
from typing import Any

from .errors import DesignError


def _visible(ch: str) -> str:
    """A character written with plain printable ASCII: ``<U+00E9>``."""
    return f"<U+{ord(ch):04X}>"


def c_comment(text: str) -> str:
    """``text`` made safe inside a one-line C ``/* ... */`` comment, for any input.

    Guarantees: the result is printable ASCII only, with no backslash, no ``*/``, no ``/*``
    and no ``??`` (so no trigraph, no line splice, no nested-comment warning under
    ``-std=c99 -Wall -Wextra -Werror -pedantic``). Every other character, and the second
    character of such a pair, is written as ``<U+XXXX>``; plain ASCII text is unchanged.
    """
    out: list[str] = []
    prev = ""
    for ch in text:
        keep = " " <= ch <= "~" and ch != "\\" and prev + ch not in ("*/", "/*", "??")
        piece = ch if keep else _visible(ch)
        out.append(piece)
        prev = piece[-1]
    return "".join(out)


_XML_ILLEGAL = re.compile(r"[^\t\n\r\x20-\uD7FF\uE000-\uFFFD\U00010000-\U0010FFFF]")
_HTML_ILLEGAL = re.compile(r"[^\t\n\f\r\x20-\x7E\xA0-\uD7FF\uE000-\uFFFD\U00010000-\U0010FFFF]")
_XML_TEXT = {"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&apos;", "\r": "&#13;"}
_XML_ATTR = {**_XML_TEXT, "\t": "&#9;", "\n": "&#10;"}


def _xml_escape(text: str, table: dict[str, str]) -> str:
    text = _XML_ILLEGAL.sub(lambda m: _visible(m.group()), text)
    return "".join(table.get(ch, ch) for ch in text)


def xml_text(text: str) -> str:
    """``text`` as XML 1.0 character data: ``& < > " '`` as entities, CR as ``&#13;`` (kept
    through end-of-line normalisation), characters XML 1.0 forbids (controls but tab, LF, CR;
    lone surrogates; U+FFFE, U+FFFF) as ``<U+XXXX>``. Parsers read back ``text`` exactly when it
    has no forbidden character."""
    return _xml_escape(text, _XML_TEXT)


def xml_attr(text: str) -> str:
    """``text`` as a double-quoted XML attribute value, quotes included (like
    ``xml.sax.saxutils.quoteattr``): :func:`xml_text` plus tab and LF as character references,
    so attribute-value normalisation leaves them intact."""
    return '"' + _xml_escape(text, _XML_ATTR) + '"'


def html_text(text: str) -> str:
    """``text`` as HTML text or a quoted attribute value: ``html.escape(quote=True)``, with
    control characters (other than tab, LF, FF, CR), DEL, C1 controls, lone surrogates and
    U+FFFE/U+FFFF written visibly as ``<U+XXXX>``."""
    return html.escape(_HTML_ILLEGAL.sub(lambda m: _visible(m.group()), text), quote=True)


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)`` for a one-line message, cut to about ``limit`` characters. An integer
    beyond 10³⁰ is named, not printed (Python refuses to print one of over 4300 digits)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**30:
        return "a huge integer"
    text = one_line(repr(value))
    return text if len(text) <= limit else f"{text[:limit - 5]}...{text[-3:]}"


def one_line(text: str) -> str:
    """``text`` for a one-line message: unprintable characters (newlines too) as ``<U+XXXX>``."""
    return "".join(ch if ch.isprintable() else _visible(ch) for ch in text)


# C identifiers and file names

C_RESERVED = frozenset("""
    auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef
    union unsigned void volatile while _Bool _Complex _Imaginary
    bool true false complex imaginary main errno assert NULL EOF NAN INFINITY HUGE_VAL I
    size_t int32_t uint32_t int64_t uint64_t float_t double_t stdin stdout stderr
    abs exit abort malloc calloc realloc free memcpy memset printf
    sin cos tan asin acos atan atan2 sinh cosh tanh asinh acosh atanh exp exp2 expm1 log log2
    log10 log1p sqrt cbrt pow hypot fabs fmin fmax fmod floor ceil round trunc copysign
""".split())
"""C99 keywords, standard macros, types and library functions a generated prefix must not be."""

_C_PREFIX = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,62}")


def _collides(prefix: str) -> bool:
    return prefix.lower() == "petal" or prefix.lower().startswith("petal_")


# A prefix becomes file and target names too: <prefix>.h and <prefix>.c next to the runtime's
# files (and, in the test firmware, next to runtime/cortex-m4/'s), the CMake target <prefix>
# and the archive lib<prefix>.a. Each group below breaks a build, compared without regard to
# case (a case-insensitive file system finds Math.h for <math.h>).
CMAKE_TARGETS = frozenset("""
    all clean help install test package package_source edit_cache rebuild_cache
    list_install_components preinstall depend all_build zero_check run_tests
    nightly nightlymemorycheck experimental continuous
""".split()) | {f"{mode}{step}" for mode in ("nightly", "experimental", "continuous")
                for step in ("start", "update", "configure", "build", "test", "coverage",
                             "memcheck", "submit")}
"""Target names CMake reserves, itself or with ``enable_testing()``/``CPack``/``CTest`` in the
project that adds the folder."""
C_HEADERS = frozenset("""
    assert complex ctype errno fenv float inttypes iso646 limits locale math setjmp signal
    stdalign stdarg stdatomic stdbit stdbool stdckdint stddef stdint stdio stdlib stdnoreturn
    string tgmath threads time uchar wchar wctype
    alloca endian features strings unistd syslimits newlib ieeefp reent malloc memory fcntl
    pthread sched arm_acle arm_fp16 arm_cmse arm_neon arm_mve
""".split())
"""Headers an include path holding ``<prefix>.h`` would shadow (``-I`` is searched before the
system's folders, even for ``<math.h>``): C89–C23's, and those glibc, newlib and GCC's ARM
headers include from their top folder."""
RUNTIME_FILES = frozenset({"harness", "harness_io", "robot_harness", "startup", "semihost"})
"""runtime/cortex-m4/'s sources besides the runtime's own ``petal*`` files (which the
``petal`` rule covers): the test firmware compiles them next to ``<prefix>.c``, one object
file each (``harness.o``…), and includes ``semihost.h``."""
TOOLCHAIN_LIBRARIES = frozenset("""
    c m g gcc gcc_s dl rt pthread util atomic ssp mvec rdimon nosys gomp quadmath stdc
""".split())
"""Libraries a link line names (``-lm``): ``lib<prefix>.a`` would stand in for them."""


def build_name_problem(prefix: str) -> str | None:
    """Why ``prefix`` (a C identifier) breaks a build as a file or target name, or None."""
    low = prefix.lower()
    if low in CMAKE_TARGETS:
        return "is a target name CMake reserves (the generated library target's name)"
    if low in C_HEADERS:
        return f"would name the header {prefix}.h, which shadows the C library's <{low}.h>"
    if low in RUNTIME_FILES:
        return (f"would name {prefix}.c and {prefix}.o, which collide with the firmware's "
                f"runtime/cortex-m4/{low}.c")
    if low in TOOLCHAIN_LIBRARIES:
        return f"would name lib{prefix}.a, which stands in for the C toolchain's -l{low}"
    if low.upper() in _DEVICES:
        return f"would name {prefix}.h, a device name on Windows"
    return None


def check_c_prefix(prefix: str, where: str) -> str:
    """``prefix`` if it is safe as the prefix of generated C names and file names.

    Raises :class:`DesignError` (one line naming ``where`` and the value) unless ``prefix``
    matches ``[A-Za-z][A-Za-z0-9_]{0,62}`` (so no leading underscore, which the C standard
    reserves before an uppercase letter or another underscore), is not in :data:`C_RESERVED`,
    is neither ``petal`` nor starts with ``petal_`` in any case, and is no name that breaks a
    build as a file or target name (:func:`build_name_problem`).
    """
    if not isinstance(prefix, str) or not _C_PREFIX.fullmatch(prefix):
        problem = "is not a C prefix (a letter, then up to 62 letters, digits or underscores)"
    elif prefix in C_RESERVED:
        problem = "is a reserved C keyword or standard library name"
    elif _collides(prefix):
        problem = "collides with the Petal runtime's own symbols (petal_*, PETAL_*)"
    else:
        problem = build_name_problem(prefix)
        if problem is None:
            return prefix
    raise DesignError(f"{one_line(where)}: {prefix!r} {problem}")


def check_design_name(name: str) -> str:
    """``name`` if the C prefix it gives (:func:`default_c_prefix`) is no name that breaks a
    build (:func:`build_name_problem`); else a one-line :class:`DesignError` naming ``name``."""
    prefix = default_c_prefix(name)
    problem = build_name_problem(prefix)
    if problem is not None:
        raise DesignError(f"name: {short_repr(name)} is also the C prefix of the generated "
                          f"code, and {prefix!r} {problem}; rename the design")
    return name


def default_c_prefix(name: str) -> str:
    """A valid C prefix derived from a design name: non-identifier characters become ``_``,
    a leading digit or underscore gets ``d_``, at most 63 characters; a reserved result gets
    ``_design`` appended and a collision with the runtime (``petal``, ``petal_*``) gets ``d_``
    prepended. :func:`check_c_prefix` accepts the result for any input but a name that breaks
    a build as a file or target name (``all``, ``math``, ``harness``: :func:`build_name_problem`),
    which the loader refuses (:func:`check_design_name`)."""
    prefix = re.sub(r"[^A-Za-z0-9_]", "_", name) or "design"
    if not prefix[0].isalpha():
        prefix = "d_" + prefix
    prefix = prefix[:63]
    if prefix in C_RESERVED:
        prefix = prefix[:56] + "_design"
    if _collides(prefix):
        prefix = ("d_" + prefix)[:63]
    return prefix


_DEVICES = {"CON", "PRN", "AUX", "NUL", *(f"{d}{i}" for d in ("COM", "LPT") for i in range(10))}


def safe_file_stem(text: str) -> str:
    """A file-name stem from a design name: only ``[A-Za-z0-9._-]``, no leading ``.`` or
    ``-`` (no hidden file, no option look-alike), no trailing ``.``, at most 80 characters,
    never empty, ``.``, ``..`` or a Windows device name."""
    stem = re.sub(r"[^A-Za-z0-9._-]+", "_", text).lstrip(".-")[:80].rstrip(".")
    if not stem:
        return "design"
    if stem.split(".")[0].upper() in _DEVICES:
        stem = ("_" + stem)[:80].rstrip(".")
    return stem


def is_plain_name(name: str) -> bool:
    """Whether ``name`` is a plain file name inside a folder: not empty, ``.`` or ``..``, no
    path separator, no NUL."""
    return (isinstance(name, str) and name not in ("", ".", "..")
            and not any(c in name for c in "/\\\0"))


# Output folders Petal owns
