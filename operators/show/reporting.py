"""The operators' one way of turning an action into Blender's result sets."""


def run_and_report(op, action, info, errors=(ValueError,)):
    """Call `action()`; on one of `errors` report it as the ERROR line and
    return CANCELLED, else report `info(result)` and return FINISHED."""
    try:
        out = action()
    except errors as e:
        op.report({"ERROR"}, str(e))
        return {"CANCELLED"}
    op.report({"INFO"}, info(out))
    return {"FINISHED"}
