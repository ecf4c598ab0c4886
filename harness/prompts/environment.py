"""The Jinja environment of the prompt templates: a sandbox with bounded time, size and depth.

User template directories are untrusted (docs/prompts.md "Limits"). On top of Jinja's
:class:`~jinja2.sandbox.ImmutableSandboxedEnvironment` (no private attributes, no mutating
methods), every render runs under a :class:`RenderLimits` budget checked cooperatively by the
sandbox itself (the bounds and size estimates: :mod:`harness.prompts.limits`):

* time: a wall-clock deadline, checked at every call, loop, filter and output;
* loops: ``range`` is capped, and so is the total number of loop iterations of a render;
* size: every text or list a template builds (``*``, ``+``, ``~``, ``%``, ``str.format``,
  ``replace``, ``join``, ``indent``, literals, filter results) and every value it writes is
  capped, as is all text a render produces (buffers included) and the rendered prompt;
* numbers: integer results of ``*`` and ``**`` are capped in bits; float overflow is an error;
* depth: nested calls (recursive macros) are capped.

A limit that is hit raises :class:`RenderLimitError` inside the template, so the error carries
the template's file and line. Compile-time constant folding is off (Jinja would otherwise
evaluate ``{{ 'a' * 300000000 }}`` while compiling, outside every check).
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from functools import update_wrapper
from types import BuiltinMethodType
from typing import Any

import jinja2
from jinja2 import nodes
from jinja2.compiler import CodeGenerator, Frame
from jinja2.runtime import Macro
from jinja2.sandbox import ImmutableSandboxedEnvironment
from jinja2.utils import Namespace

from harness.prompts.errors import TemplateError
from harness.prompts.formatting import FrameText, deg, num
from harness.prompts.header import TEMPLATE_SUFFIX
from harness.prompts.limits import (
    CURRENT_BUDGET,
    Budget,
    RenderLimitError,
    RenderLimits,
    check_filter_growth,
    check_format,
    check_join,
    check_printf,
    check_replace,
    is_int,
    safe_len,
    size_of,
)

#: str methods a template may call (the others can build huge texts: ljust, center, zfill,
#: expandtabs, translate, ...; or are useless in a prompt).
_STR_METHODS = frozenset(
    "capitalize casefold count endswith find format format_map index isalnum isalpha isdecimal "
    "isdigit islower isnumeric isspace istitle isupper join lower lstrip partition removeprefix "
    "removesuffix replace rfind rindex rpartition rsplit rstrip split splitlines startswith strip "
    "swapcase title upper".split()
)


class _CodeGenerator(CodeGenerator):
    """Jinja's code generator plus the hooks of :class:`BoundedEnvironment`.

    ``for`` iterables go through ``environment.guard_iter``, ``~`` through
    ``environment.guard_concat``, list/tuple/dict literals through ``environment.guard_value``,
    and every output statement accounts its literal text (``environment.account``).
    """

    _guarded_iter: nodes.Node | None = None

    def visit(self, node: nodes.Node, *args: Any, **kwargs: Any) -> Any:
        if node is not None and node is self._guarded_iter:
            self._guarded_iter = None
            self.write("environment.guard_iter(")
            super().visit(node, *args, **kwargs)
            self.write(")")
            return None
        return super().visit(node, *args, **kwargs)

    def visit_For(self, node: nodes.For, frame: Frame) -> None:
        saved, self._guarded_iter = self._guarded_iter, node.iter
        try:
            super().visit_For(node, frame)
        finally:
            self._guarded_iter = saved

    def visit_Output(self, node: nodes.Output, frame: Frame) -> None:
        static = sum(len(c.data) for c in node.nodes if isinstance(c, nodes.TemplateData))
        if static and not (frame.require_output_check and self.has_known_extends):
            self.writeline(f"environment.account({static})")
        super().visit_Output(node, frame)

    def visit_Concat(self, node: nodes.Concat, frame: Frame) -> None:
        self.write("environment.guard_concat((")
        for arg in node.nodes:
            self.visit(arg, frame)
            self.write(", ")
        self.write("))")

    def _guarded_literal(self, visit: Callable[[Any, Frame], None], node: Any, frame: Frame) -> None:
        if getattr(node, "ctx", "load") != "load":
            visit(node, frame)
            return
        self.write("environment.guard_value(")
        visit(node, frame)
        self.write(")")

    def visit_List(self, node: nodes.List, frame: Frame) -> None:
        self._guarded_literal(super().visit_List, node, frame)

    def visit_Tuple(self, node: nodes.Tuple, frame: Frame) -> None:
        self._guarded_literal(super().visit_Tuple, node, frame)

    def visit_Dict(self, node: nodes.Dict, frame: Frame) -> None:
        self._guarded_literal(super().visit_Dict, node, frame)


def _finalize_for(env: BoundedEnvironment) -> Callable[[Any], Any]:
    """``environment.finalize``: every ``{{ expression }}`` is size-checked and accounted.

    One call per expression (the checks of :class:`~harness.prompts.limits.Budget` inlined:
    a prompt has about 300 expressions, so this is the sandbox's hottest path).
    """
    get = CURRENT_BUDGET.get
    monotonic = time.monotonic

    def finalize(value: Any) -> Any:
        b = get() or env._idle
        t = type(value)
        if t is str:
            n = len(value)
            if n > b.max_text:
                raise RenderLimitError(f"text longer than {b.max_text} characters")
        elif t is int or t is float or t is bool or value is None:
            n = 1
        else:
            n = size_of(value, b.max_text)
        b.work += n
        if b.work > b.max_work:
            b.produce(0)  # raises, with the message
        if monotonic() > b.deadline:
            b.tick()  # raises, with the message
        return value

    return finalize


def _fail(message: str) -> None:
    """Global ``fail(message)``: abort the render with this message."""
    raise jinja2.TemplateRuntimeError(str(message))


class BoundedEnvironment(ImmutableSandboxedEnvironment):
    """The prompts' Jinja environment (see the module docstring)."""

    code_generator_class = _CodeGenerator
    intercepted_binops = frozenset({"*", "**", "%", "+"})

    def __init__(self, loader: jinja2.BaseLoader, limits: RenderLimits | None = None):
        # auto_reload off: the registry checks the files itself (stat signature) and clears the
        # compiled cache when a source changed. optimized off: no compile-time evaluation.
        super().__init__(
            loader=loader,
            undefined=jinja2.StrictUndefined,
            trim_blocks=True,
            lstrip_blocks=True,
            keep_trailing_newline=True,
            autoescape=False,
            auto_reload=False,
            cache_size=-1,
            optimized=False,
            finalize=_finalize_for(self),
        )
        self.limits = limits or RenderLimits()
        self._idle = Budget(self.limits, deadline=float("inf"))
        self.filters["num"] = num
        self.filters["deg"] = deg
        self.filters = {name: self._guard_filter(name, f) for name, f in self.filters.items()}
        self.globals.pop("lipsum", None)
        self.globals["range"] = self._range
        self.globals["fail"] = _fail

    # budget --------------------------------------------------------------------
    def budget(self) -> Budget:
        """The running render's budget (an unbounded-time one outside :meth:`render`)."""
        return CURRENT_BUDGET.get() or self._idle

    def render(self, template: jinja2.Template, variables: dict[str, Any]) -> str:
        """Render ``template`` under a fresh budget; the rendered text.

        Raises:
            RenderLimitError: a limit was hit (as any other template exception: inside the
                template, with Jinja's rewritten traceback).
        """
        limits = self.limits
        token = CURRENT_BUDGET.set(Budget(limits, deadline=time.monotonic() + limits.timeout_s))
        try:
            parts: list[str] = []
            size = 0
            gen = template.generate(variables)
            for chunk in gen:
                size += len(chunk) if chunk.isascii() else len(chunk.encode("utf-8"))
                if size > limits.max_prompt_bytes:
                    gen.throw(RenderLimitError(f"rendered prompt exceeds {limits.max_prompt_bytes} bytes"))
                parts.append(chunk)
            return "".join(parts)
        finally:
            CURRENT_BUDGET.reset(token)

    # hooks of the generated code -------------------------------------------------
    def account(self, n: int) -> None:
        """Literal template text about to be written (``n`` characters)."""
        b = CURRENT_BUDGET.get() or self._idle
        b.work += n
        if b.work > b.max_work:
            b.produce(0)  # raises, with the message

    def guard_iter(self, iterable: Any) -> Any:
        """A ``for`` loop's iterable: its iterations are counted against the budget."""
        b = self.budget()
        n = safe_len(iterable)
        if n is None:
            return self._counted(iterable, b)
        b.iterate(n)
        return iterable

    @staticmethod
    def _counted(iterable: Iterable[Any], b: Budget) -> Iterator[Any]:
        for item in iterable:
            b.iterate(1)
            yield item

    def guard_concat(self, values: tuple[Any, ...]) -> str:
        """``a ~ b ~ ...``: each part and the result capped."""
        b = self.budget()
        limit = b.limits.max_text
        parts = []
        total = 0
        for v in values:
            if type(v) is not str:
                size_of(v, limit)
                v = str(v)
            total += len(v)
            if total > limit:
                raise RenderLimitError(f"text longer than {limit} characters")
            parts.append(v)
        return "".join(parts)

    def guard_value(self, value: Any) -> Any:
        """A list, tuple or dict literal, or a call's result: its size capped."""
        t = type(value)
        if t is str:
            if len(value) > self.limits.max_text:
                raise RenderLimitError(f"text longer than {self.limits.max_text} characters")
        elif t in (list, tuple, dict, set, frozenset, Namespace):
            size_of(value, self.limits.max_text)
        return value

    # sandbox overrides -------------------------------------------------------------
    def getattr(self, obj: Any, attribute: str) -> Any:
        if type(obj) is FrameText:  # plain str/bool data built by us: no per-access checks
            try:
                return obj[attribute]
            except KeyError:
                pass
        return super().getattr(obj, attribute)

    def is_safe_attribute(self, obj: Any, attr: str, value: Any) -> bool:
        if isinstance(obj, str) and attr not in _STR_METHODS:
            return False
        return super().is_safe_attribute(obj, attr, value)

    def call(__self, __context: Any, __obj: Any, *args: Any, **kwargs: Any) -> Any:  # noqa: N805
        b = __self.budget()
        b.tick()
        if isinstance(__obj, BuiltinMethodType) and isinstance(__obj.__self__, str):
            __self._check_str_method(__obj.__self__, __obj.__name__, args, kwargs)
        b.depth += 1
        try:
            if b.depth > b.limits.max_depth:
                kind = "macro" if isinstance(__obj, Macro) else "call"
                raise RenderLimitError(f"more than {b.limits.max_depth} nested calls (recursive {kind}?)")
            result = super().call(__context, __obj, *args, **kwargs)
        finally:
            b.depth -= 1
        return __self.guard_value(result)

    def call_binop(self, context: Any, operator: str, left: Any, right: Any) -> Any:
        limits = self.limits
        self.budget().tick()
        if operator == "*":
            self._check_repeat(left, right)
            self._check_repeat(right, left)
            if is_int(left) and is_int(right) and left.bit_length() + right.bit_length() > limits.max_int_bits:
                raise RenderLimitError(f"integer product larger than {limits.max_int_bits} bits")
        elif operator == "**":
            if is_int(left) and is_int(right) and right > 0 and abs(left) > 1:
                if (abs(left).bit_length() - 1) * right > limits.max_int_bits:
                    raise RenderLimitError(f"power too large: more than {limits.max_int_bits} bits")
            try:
                return self.guard_value(self.binop_table[operator](left, right))
            except OverflowError:
                raise RenderLimitError("power too large: float overflow") from None
        elif operator == "%":
            if isinstance(left, str):
                check_printf(left, limits.max_text)
                size_of(right, limits.max_text)
        elif operator == "+":
            if isinstance(left, str | list | tuple) and isinstance(right, str | list | tuple):
                size_of(left, limits.max_text)
                size_of(right, limits.max_text)
                if len(left) + len(right) > limits.max_text:
                    raise RenderLimitError(f"text or list longer than {limits.max_text}")
        return self.guard_value(self.binop_table[operator](left, right))

    def wrap_str_format(self, value: Any) -> Callable[..., str] | None:
        wrapped = super().wrap_str_format(value)
        if wrapped is None:
            return None
        fmt, limit = value.__self__, self.limits.max_text

        def checked(*args: Any, **kwargs: Any) -> str:
            check_format(fmt, limit)
            for a in (*args, *kwargs.values()):
                size_of(a, limit)
            return wrapped(*args, **kwargs)

        return update_wrapper(checked, value)

    def _range(self, *args: Any) -> range:
        r = range(*args)
        n = safe_len(r)
        if n is None or n > self.limits.max_range:
            shown = "more than sys.maxsize" if n is None else str(n)
            raise RenderLimitError(f"range of {shown} items; the limit is {self.limits.max_range}")
        return r

    # size checks ---------------------------------------------------------------------
    def _check_repeat(self, seq: Any, times: Any) -> None:
        if isinstance(seq, str | list | tuple) and is_int(times) and times > 1:
            limit = self.limits.max_text
            if times > limit or size_of(seq, limit) * times > limit:
                raise RenderLimitError(f"text or list longer than {limit} (repeated {times} times)")

    def _check_str_method(self, s: str, name: str, args: tuple, kwargs: dict) -> None:
        limit = self.limits.max_text
        if name == "replace" and len(args) >= 2 and isinstance(args[0], str) and isinstance(args[1], str):
            check_replace(s, args[0], args[1], args[2] if len(args) > 2 else kwargs.get("count", -1), limit)
        elif name == "join" and args:
            check_join(s, args[0], limit)

    def _guard_filter(self, name: str, func: Callable[..., Any]) -> Callable[..., Any]:
        """``func`` with the budget's checks before and after (argument sizes, result size)."""
        limit = self.limits.max_text
        offset = 1 if getattr(func, "jinja_pass_arg", None) is not None else 0

        def guarded(*args: Any, **kwargs: Any) -> Any:
            self.budget().tick()
            value = args[offset] if len(args) > offset else None
            rest = args[offset + 1 :]
            for a in (*rest, *kwargs.values()):
                if is_int(a) and abs(a) > limit:
                    raise RenderLimitError(f"filter {name!r}: argument {a} larger than {limit}")
                if not isinstance(a, int | float | bool) and a is not None:
                    size_of(a, limit)
            if name == "join" and safe_len(value) is None and not isinstance(value, jinja2.Undefined):
                value = list(value)
                args = (*args[:offset], value, *rest)
            if isinstance(value, list | tuple | dict | set | frozenset | Namespace):
                size_of(value, limit)
            if isinstance(value, str):
                check_filter_growth(name, value, rest, kwargs, limit)
            elif name == "join" and value is not None and not isinstance(value, jinja2.Undefined):
                sep = rest[0] if rest else kwargs.get("d", "")
                check_join(sep if isinstance(sep, str) else "", value, limit)
            return self.guard_value(func(*args, **kwargs))

        return update_wrapper(guarded, func)


def template_location(exc: BaseException, known: Iterable[str]) -> tuple[str, int] | None:
    """The innermost traceback frame inside a template file (Jinja rewrites tracebacks)."""
    known = set(known)
    found = None
    for fr in traceback.extract_tb(exc.__traceback__):
        if fr.filename in known or fr.filename.endswith(TEMPLATE_SUFFIX):
            found = (fr.filename, fr.lineno or 0)
    return found


def as_template_error(exc: Exception, default_file: str, known: Iterable[str]) -> TemplateError:
    """The :class:`TemplateError` for any exception raised while compiling or rendering."""
    if isinstance(exc, TemplateError):
        return exc
    if isinstance(exc, jinja2.TemplateSyntaxError):
        return TemplateError(exc.filename or default_file, exc.lineno, f"Jinja syntax error: {exc.message}")
    file, line = template_location(exc, known) or (default_file, 0)
    if isinstance(exc, jinja2.TemplateNotFound):
        return TemplateError(file, line, f"missing partial {exc.name!r}")
    if isinstance(exc, jinja2.UndefinedError):
        return TemplateError(file, line, f"undefined variable: {exc.message}")
    if isinstance(exc, RenderLimitError):
        return TemplateError(file, line, f"render limit: {exc}")
    if isinstance(exc, RecursionError):
        return TemplateError(file, line, "recursion too deep")
    return TemplateError(file, line, f"{type(exc).__name__}: {exc}")


__all__ = ["BoundedEnvironment", "RenderLimitError", "RenderLimits", "as_template_error", "template_location"]
