"""Passing large named tuples to compiled functions by reference, and calling compiled functions without
linking them.

numba passes every argument by value, flattened: an array is its meminfo, parent, size, item size, data
pointer, shape and strides, so a model's :class:`~flexarm.equations.dynamics.Form` and its
:class:`~flexarm.equations.dynamics.Scratch` are about 420 machine words, copied onto the stack at every
call of the equations. In the integration loop that copy cost as much as a third of an evaluation.

:func:`by_ref` stores such a value once in the calling function's stack frame and gives a typed pointer to
it; :func:`deref` in the callee reads back the value, and the compiler loads only the fields the callee
uses. The pointer is valid while the function that made it runs, so it is only passed down into calls,
never stored or returned. Both are for functions compiled without the reference-counting runtime
(``_nrt=False``), which is how every compiled function of flexarm's loops is built.

:func:`native` calls a compiled function through its native symbol instead of linking its code into the
caller. numba links the code of every compiled function a function calls into the caller's module and
optimizes and translates that module whole, so a function that calls the kernel compiles the kernel a second
time, and the integration loop, which calls most of flexarm, compiled all of it again (module passes and
machine code: about half of its compile time). With :func:`native` each function is optimized once, in its
own library; the caller declares the callee's symbol, and the address is registered with LLVM's symbol table
when the caller is compiled and again, before its cached code is loaded, in every later process (numba's
``reload_init``). The call costs what a linked call costs; only the cross-function inlining LLVM could have
done is lost, which flexarm's large callees never got.
"""

from __future__ import annotations

import functools
import importlib

import llvmlite.binding as llvm
from llvmlite import ir
from numba import types
from numba.core import cgutils, errors
from numba.extending import intrinsic

from . import numba_cache  # noqa: F401  (first: the cache stamp of every compiled function, numba_cache's notes)

__all__ = ["by_ref", "deref", "field_ref", "item_ref", "native", "PURE"]


@intrinsic
def by_ref(typingctx, value):
    """A pointer to a copy of ``value`` in the caller's frame (one store of it, at this call)."""
    if not isinstance(value, types.BaseTuple):
        return None  # (for tuples of arrays: an array alone is cheaper passed as it is)

    def codegen(context, builder, signature, args):
        model = context.data_model_manager[signature.args[0]]
        ptr = cgutils.alloca_once(builder, model.get_data_type())
        builder.store(model.as_data(builder, args[0]), ptr)
        return ptr

    return types.CPointer(value)(value), codegen


def _load_invariant(builder, ptr, lltype, md):
    """The value of type ``lltype`` at ``ptr``, field by field, each load marked invariant."""
    if isinstance(lltype, (ir.LiteralStructType, ir.ArrayType)):
        n = len(lltype.elements) if isinstance(lltype, ir.LiteralStructType) else lltype.count
        value = ir.Constant(lltype, ir.Undefined)
        for i in range(n):
            elt = lltype.elements[i] if isinstance(lltype, ir.LiteralStructType) else lltype.element
            part = _load_invariant(builder, cgutils.gep_inbounds(builder, ptr, 0, i), elt, md)
            value = builder.insert_value(value, part, i)
        return value
    load = builder.load(ptr)
    load.set_metadata("invariant.load", md)
    return load


@intrinsic
def deref(typingctx, ptr):
    """The value ``ptr`` (from :func:`by_ref`) points to.

    Its loads are marked invariant (the value does not change while the callee runs), so the compiler may load
    a field again where it is used instead of keeping it in a spilled register, as it does with arguments passed
    on the stack. The function that calls ``deref`` is therefore kept from being inlined into its callers (where
    the ``by_ref`` store could precede it); call ``deref`` only in a function compiled apart (not
    ``inline="always"``) from the one that made the reference.
    """
    if not isinstance(ptr, types.CPointer) or not isinstance(ptr.dtype, types.BaseTuple):
        return None

    def codegen(context, builder, signature, args):
        builder.function.attributes.add("noinline")
        model = context.data_model_manager[signature.return_type]
        md = builder.module.add_metadata([])
        data = _load_invariant(builder, args[0], model.get_data_type(), md)
        value = model.from_data(builder, data)
        if context.enable_nrt:  # (a borrowed value: the caller's references stay its own)
            context.nrt.incref(builder, signature.return_type, value)
        return value

    return ptr.dtype(ptr), codegen


@intrinsic(prefer_literal=True)
def field_ref(typingctx, ptr, key):
    """A pointer to one field of the tuple ``ptr`` points to: ``key`` is a name of a named tuple's field or a
    position (a constant). Passes a part of a value made by :func:`by_ref` on, with no copy."""
    if not isinstance(ptr, types.CPointer) or not isinstance(ptr.dtype, types.BaseTuple):
        return None
    tup = ptr.dtype
    if isinstance(key, types.StringLiteral) and isinstance(tup, types.BaseNamedTuple):
        if key.literal_value not in tup.fields:
            raise errors.TypingError(f"field_ref: {tup} has no field {key.literal_value!r}")
        i = tup.fields.index(key.literal_value)
    elif isinstance(key, types.IntegerLiteral) and 0 <= key.literal_value < len(tup.types):
        i = key.literal_value
    else:
        return None

    def codegen(context, builder, signature, args):
        return cgutils.gep_inbounds(builder, args[0], 0, i)

    return types.CPointer(tup.types[i])(ptr, key), codegen


@intrinsic
def item_ref(typingctx, lst, index):
    """A pointer to item ``index`` of the typed list ``lst`` where the list holds it: no copy of the item and no
    reference counting of its arrays (the list keeps them alive). No bounds check: the caller checks ``index``
    against ``len(lst)``, and the list must not grow while the pointer is used."""
    if not isinstance(lst, types.ListType) or not isinstance(index, types.Integer):
        return None

    def codegen(context, builder, signature, args):
        from numba.typed.listobject import _container_get_data, ll_list_type, ll_voidptr_type

        fnty = ir.FunctionType(ll_voidptr_type, [ll_list_type])
        fn = cgutils.get_or_insert_function(builder.module, fnty, "numba_list_base_ptr")
        base = builder.call(fn, [_container_get_data(context, builder, signature.args[0], args[0])])
        items = builder.bitcast(base, context.get_data_type(signature.args[0].item_type).as_pointer())
        return cgutils.gep(builder, items, args[1])

    return types.CPointer(lst.item_type)(lst, index), codegen


def _overload(dispatcher, argtys: tuple):
    """The compile result of ``dispatcher`` for ``argtys`` (compiled, or loaded from the cache, first) and the
    address of its native function."""
    dispatcher.compile(argtys)
    cres = dispatcher.overloads[argtys]
    address = int(cres.library.get_pointer_to_function(cres.fndesc.llvm_func_name))
    if address == 0:
        raise RuntimeError(f"{dispatcher.py_func.__qualname__}: its native function was not found in its library")
    return cres, address


_STALE = ("run `make clean` (or delete numba's cache of flexarm: the .nbi and .nbc files under src/, or under "
          "NUMBA_CACHE_DIR) and compile again")


def _lookup(module: str, qualname: str):
    """The object ``module.qualname``."""
    obj = importlib.import_module(module)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    return obj


def _register(module: str, qualname: str, argtys: tuple, symbol: str, restype) -> None:
    """Before a function's cached code that calls ``module.qualname`` through :func:`native` is loaded: that
    function's native code for ``argtys`` (compiled or loaded now) under the symbol the caller was compiled
    against."""
    try:
        cres, address = _overload(_lookup(module, qualname), argtys)
    except Exception as exc:  # (a callee renamed, moved, or given other parameters since its caller was cached)
        raise RuntimeError(f"flexarm's compiled cache is stale: {module}.{qualname} no longer takes the arguments "
                           f"its cached caller passes ({exc}); {_STALE}") from exc
    if cres.signature.return_type != restype:
        raise RuntimeError(f"flexarm's compiled cache is stale: {qualname} now returns {cres.signature.return_type}, "
                           f"where its cached caller expects {restype}; {_STALE}")
    llvm.add_symbol(symbol, address)


@intrinsic
def native(typingctx, fn, *args):
    """``fn(*args)`` for a compiled function ``fn``, called through its native symbol rather than linked into the
    caller (see the module's notes). ``fn`` is compiled (or loaded) for the arguments' types when the caller is
    typed; an exception it raises propagates as from a direct call. Every argument is passed, by position (no
    defaults), and ``fn`` must be reachable as ``module.qualname`` (a module-level function, not one made inside
    another), since later processes find it that way before its cached callers load."""
    if not isinstance(fn, types.Dispatcher):
        return None
    if len(args) == 1 and isinstance(args[0], types.StarArgTuple):
        args = tuple(args[0].types)
    argtys = tuple(types.unliteral(a) for a in args)
    dispatcher = fn.dispatcher
    py = dispatcher.py_func
    try:
        found = _lookup(py.__module__, py.__qualname__)
    except (ImportError, AttributeError):
        found = None
    if found is not dispatcher:
        raise errors.TypingError(f"native: {py.__module__}.{py.__qualname__} does not name this compiled function; "
                                 "only a module-level compiled function can be called natively")
    cres, address = _overload(dispatcher, argtys)
    restype = cres.signature.return_type
    symbol = cres.fndesc.llvm_func_name
    llvm.add_symbol(symbol, address)
    reload = functools.partial(_register, py.__module__, py.__qualname__, argtys, symbol, restype)

    def codegen(context, builder, signature, cargs):
        context.active_code_library._reload_init.add(reload)
        fnty = context.call_conv.get_function_type(restype, argtys)
        callee = cgutils.get_or_insert_function(builder.module, fnty, symbol)
        values = [context.cast(builder, builder.extract_value(cargs[1], i), a, t)
                  for i, (a, t) in enumerate(zip(args, argtys))]
        status, out = context.call_conv.call_function(builder, callee, restype, argtys, values)
        with cgutils.if_unlikely(builder, status.is_error):
            context.call_conv.return_status_propagate(builder, status)
        return out

    return restype(fn, types.StarArgTuple(tuple(args))), codegen


#: their pure-Python twins (a reference is the value itself), for compiled code run as Python on symbolic arrays
#: (:func:`flexarm.equations.symbolic.pure`, which also gives :func:`native` its twin: the callee's, called)
PURE = {by_ref: lambda value: value, deref: lambda ref: ref,
        field_ref: lambda ref, key: getattr(ref, key) if isinstance(key, str) else ref[key]}
