"""What the generated folders share, for `generate` (the model's FK, Jacobian, IK and controller)
and `tasks` (a task controller): the part names, the strict warning flags their C is clean under,
the templates and their renderer, the exported-name prefix (checked, then applied to every name
and file), and the record of what a run wrote.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

from .folder import MANIFEST

TEMPLATES = Path(__file__).resolve().parent / "templates"
PARTS = ("fk", "jacobian", "ik", "controller")
# The flags ccik.codegen.build compiles a folder with (warnings are errors).
STRICT_CFLAGS = "-std=c99 -O2 -Wall -Wextra -Werror -pedantic"
# The warnings every generated and copied file (main.c included) is clean under, in both
# precisions, on gcc and clang: the folder's Makefile and CMake build use them.
WARN_CFLAGS = ("-std=c99 -Wall -Wextra -Werror -pedantic -Wconversion -Wsign-conversion -Wdouble-promotion "
               "-Wshadow")


@dataclass(frozen=True)
class Generated:
    """What `generate` (or `generate_task_controller`) wrote: the folder, its C sources, and the
    parts included."""

    out_dir: Path
    sources: tuple[str, ...]
    what: tuple[str, ...]
    precision: str
    n_actuators: int
    files: tuple[str, ...] = ()    # every file ccik wrote (the manifest last)
    removed: tuple[str, ...] = ()  # its stale files and old build products, removed

    def manifest(self) -> dict:
        return json.loads((self.out_dir / MANIFEST).read_text())


def parse_what(what) -> tuple[str, ...]:
    """Part names, case-insensitive; repeats are allowed (a set); unknown names are named."""
    if isinstance(what, str):
        what = [w.strip() for w in what.split(",") if w.strip()]
    try:
        what = tuple(what)
    except TypeError:
        raise ValueError(f"what must be a comma list or a sequence of {', '.join(PARTS)}, got {what!r}") from None
    bad = [w for w in what if not isinstance(w, str) or w.strip().lower() not in PARTS]
    if bad:
        raise ValueError(f"what: unknown part{'s' if len(bad) > 1 else ''} {', '.join(map(repr, bad))}; "
                         f"the parts are {', '.join(PARTS)} (case-insensitive, comma-separated)")
    if not what:
        raise ValueError(f"what must name at least one of {', '.join(PARTS)}")
    need = {w.strip().lower() for w in what} | {"fk", "jacobian"}  # IK and controller call both
    return tuple(p for p in PARTS if p in need)


def render(name: str, **values) -> str:
    """The template `name` (in TEMPLATES) with every @KEY@ replaced by str(values[KEY]); a
    placeholder left unfilled is a RuntimeError."""
    text = (TEMPLATES / name).read_text()
    for key, value in values.items():
        text = text.replace("@" + key + "@", str(value))
    leftover = re.findall(r"@[A-Z][A-Z_]*@", text)
    if leftover:  # a template placeholder with no value: a bug here, not in user input
        raise RuntimeError(f"template {name}: unfilled placeholder(s) {leftover}")
    return text



PREFIX_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9]*(_[A-Za-z0-9]+)*")
_C_KEYWORDS = frozenset("""auto break case char const continue default do double else enum extern float for goto if
    inline int long register restrict return short signed sizeof static struct switch typedef union unsigned void
    volatile while asm fortran""".split())
# Not keywords in C99/C11 but macros of standard headers (keywords from C23 on for some): a
# program including the header would have the prefix replaced wherever it appears alone.
_C_HEADER_MACROS = {
    "bool": "<stdbool.h>", "true": "<stdbool.h>", "false": "<stdbool.h>", "complex": "<complex.h>",
    "imaginary": "<complex.h>", "alignas": "<stdalign.h>", "alignof": "<stdalign.h>",
    "noreturn": "<stdnoreturn.h>", "static_assert": "<assert.h>", "thread_local": "<threads.h>",
}
_C23_KEYWORDS = frozenset("bool true false alignas alignof static_assert thread_local".split())
# Names a prefix would collide with in a C build: the stems of the C standard and common POSIX
# headers (a prefix `math` writes math.h), the C runtime's libraries (`m` writes libm.a, which
# -lm would then pick), and the targets Make and CMake reserve or this folder's Makefile defines.
_C_HEADERS = frozenset("""assert complex ctype errno fenv float inttypes iso646 limits locale math setjmp signal
    stdalign stdarg stdatomic stdbool stddef stdint stdio stdlib stdnoreturn string tgmath threads time uchar
    wchar wctype unistd fcntl pthread sched semaphore strings syslog termios dirent dlfcn poll alloca malloc
    memory endian features errno""".split())
# Headers of newlib (the C library of arm-none-eabi-gcc) beyond the standard and POSIX ones above.
_NEWLIB_HEADERS = frozenset("""ar argz cpio devctl elf envlock envz fastmath fnmatch getopt glob grp iconv ieeefp
    langinfo libgen ndbm newlib paths pwd reent regdef regex search spawn stdio_ext tar unctrl utime utmp
    wordexp""".split())
# Headers firmware projects commonly hold or include: a folder's header of that name would hide
# theirs (on case-insensitive file systems too: FreeRTOS.h).
_FIRMWARE_HEADERS = {
    "main": "STM32Cube projects' main.h", "arm_math": "CMSIS-DSP's arm_math.h",
    "arm_const_structs": "CMSIS-DSP's arm_const_structs.h", "cmsis_os": "CMSIS-RTOS's cmsis_os.h",
    "cmsis_os2": "CMSIS-RTOS2's cmsis_os2.h", "cmsis_compiler": "CMSIS-Core's cmsis_compiler.h",
    "freertos": "FreeRTOS.h", "task": "FreeRTOS's task.h", "queue": "FreeRTOS's queue.h",
    "semphr": "FreeRTOS's semphr.h",
}
# The C runtime's libraries, host and newlib (-lrdimon: semihosting, -lc_nano: newlib-nano).
_SYSTEM_LIBRARIES = frozenset("""c m rt dl g gcc gcc_s nosys pthread util crypt resolv nsl stdc atomic ssp rdimon
    rdimon_nano rdpmon c_nano g_nano semihost""".split())
_BUILD_TARGETS = frozenset("""all clean help install test lib run example depend package package_source
    edit_cache rebuild_cache list_install_components install_strip""".split())
# A segment X after the first in a prefix P = Q_X_... would make a name of folder P equal one of
# folder Q when Q's names include ccik_X_Y and ccik_Y both: only `fk` (ccik_fk_jacobian and
# ccik_jacobian). Header guards and file names are kept apart otherwise (the main header's guard
# ends in _H_INCLUDED; the other files are named <prefix>-<stem>). A test derives this set again
# from a folder with every part.
COLLIDING_SEGMENTS = frozenset({"fk"})


def check_prefix(prefix, name: str = "prefix") -> str:
    """prefix as given, or ValueError naming `name` (the field: `--prefix` on the command line).

    A C identifier of lower-case letters, digits and single inner underscores (no leading,
    trailing or double underscore: those names are reserved), at most 24 characters; not a C
    keyword, a macro of a standard header (`bool`, `complex`), the stem of a C standard, POSIX,
    newlib or common firmware header (`main`, `arm_math`), a C runtime library (`m` → libm.a), a Make
    or CMake target, a name C reserves for its library (is*, to*, str*, mem*, wcs* then a
    lower-case letter), nor `ccik_...` (the default folder's names). Lower case because the macros
    carry it upper-cased: two prefixes differing only in case would share every macro (and, on
    case-insensitive file systems, every file)."""
    if not isinstance(prefix, str) or not PREFIX_PATTERN.fullmatch(prefix) or len(prefix) > 24 \
            or prefix in _C_KEYWORDS:
        raise ValueError(f"{name} must be a C identifier (a letter, then letters, digits and single inner "
                         f"underscores; at most 24 characters; not a C keyword), got {prefix!r}")
    if prefix != prefix.lower():
        raise ValueError(f"{name} must be lower case (its macros are {prefix.upper()}_*: prefixes differing only "
                         f"in case would share them, and their files on case-insensitive file systems), got "
                         f"{prefix!r}; use {prefix.lower()!r}")
    why = None
    if prefix in _C_HEADER_MACROS:
        why = (f"'{prefix}' is a macro of {_C_HEADER_MACROS[prefix]}, which a program including that header "
               f"would expand wherever the prefix stands alone" + (" (and a keyword from C23 on)"
                                                                    if prefix in _C23_KEYWORDS else ""))
    elif prefix in _C_HEADERS:
        why = f"its header {prefix}.h would hide the system header <{prefix}.h>"
    elif prefix in _NEWLIB_HEADERS:
        why = f"its header {prefix}.h would hide newlib's <{prefix}.h> (the C library of arm-none-eabi-gcc)"
    elif prefix in _FIRMWARE_HEADERS:
        why = f"its header {prefix}.h would hide {_FIRMWARE_HEADERS[prefix]}"
    elif prefix in _SYSTEM_LIBRARIES:
        why = f"its library lib{prefix}.a would be taken for the system's (-l{prefix})"
    elif prefix in _BUILD_TARGETS:
        why = f"'{prefix}' is a Make/CMake target name (the folder's CMake target carries the prefix)"
    elif re.match(r"(is|to|str|mem|wcs)[a-z]", prefix):
        why = (f"C reserves external names beginning with {re.match(r'is|to|str|mem|wcs', prefix).group()} and a "
               f"lower-case letter for its library ({prefix}_fk would be one)")
    elif prefix.startswith("ccik_"):
        why = "names ccik_* are those of a folder generated with the default prefix ccik"
    else:
        bad = [seg for seg in prefix.split("_")[1:] if seg in COLLIDING_SEGMENTS]
        if bad:
            head = prefix[:prefix.index("_" + bad[0])]
            why = (f"its names would collide with those of a folder prefixed {head!r} "
                   f"({prefix}_jacobian is {head}_fk_jacobian); use another segment than '{bad[0]}'")
    if why:
        raise ValueError(f"{name} {prefix!r} is refused: {why}")
    return prefix


def apply_prefix(files: dict[str, bytes], prefix: str) -> dict[str, bytes]:
    """The folder's files with every exported name carrying `prefix`: identifiers `ccik_*` →
    `<prefix>_*`, macros `CCIK_*` → `<PREFIX>_*` (also after -D), `ccik.h` → `<prefix>.h`,
    `libccik.a` → `lib<prefix>.a`, and the other files `ccik_<stem>.c/.h` → `<prefix>-<stem>.c/.h`:
    the hyphen, which no prefix holds, keeps them apart from the main header of a folder prefixed
    `<prefix>_<stem>` (folders `arm` and `arm_ik` share one program). The one place the prefix is
    applied (the sources in ccik/csrc keep `ccik_`, which the Python extensions compile); the
    manifest's name stays ccik_codegen.json."""
    if prefix == "ccik":
        return dict(files)
    upper = prefix.upper()
    rules = [(re.compile(r"(?<![A-Za-z0-9_])ccik_(?!codegen\.json)(\w+)\.([ch])\b"), prefix + r"-\1.\2"),
             (re.compile(r"(?<![A-Za-z0-9_])ccik_(?!codegen\.json)"), prefix + "_"),
             (re.compile(r"(?:(?<![A-Za-z0-9_])|(?<=-D))CCIK_"), upper + "_"),
             (re.compile(r"(?<![A-Za-z0-9_])ccik\.h\b"), prefix + ".h"),
             (re.compile(r"(?<![A-Za-z0-9_])libccik\.a\b"), f"lib{prefix}.a")]

    def rename(text: str) -> str:
        for pattern, repl in rules:
            text = pattern.sub(repl, text)
        return text

    return {rename(name): rename(data.decode()).encode() for name, data in files.items()}
