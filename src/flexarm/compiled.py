"""Passing large named tuples to compiled functions by reference.

numba passes every argument by value, flattened: an array is its meminfo, parent, size, item size, data
pointer, shape and strides, so a model's :class:`~flexarm.equations.dynamics.Form` and its
:class:`~flexarm.equations.dynamics.Scratch` are about 420 machine words, copied onto the stack at every
call of the equations. In the integration loop that copy cost as much as a third of an evaluation.

:func:`by_ref` stores such a value once in the calling function's stack frame and gives a typed pointer to
it; :func:`deref` in the callee reads back the value, and the compiler loads only the fields the callee
uses. The pointer is valid while the function that made it runs, so it is only passed down into calls,
never stored or returned. Both are for functions compiled without the reference-counting runtime
(``_nrt=False``), which is how every compiled function of flexarm's loops is built.
"""

from __future__ import annotations

from llvmlite import ir
from numba import types
from numba.core import cgutils, errors
from numba.extending import intrinsic

__all__ = ["by_ref", "deref", "field_ref", "item_ref", "PURE"]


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


#: their pure-Python twins (a reference is the value itself), for compiled code run as Python on symbolic arrays
#: (:func:`flexarm.equations.symbolic.pure`)
PURE = {by_ref: lambda value: value, deref: lambda ref: ref,
        field_ref: lambda ref, key: getattr(ref, key) if isinstance(key, str) else ref[key]}
