"""The life cycle of a wrapper that attaches substep hooks: copies, pickles and ``close`` (private).

A wrapper that puts a :class:`~safe_joints.engine.hooks.SubstepHook` on an env's
:class:`~safe_joints.engine.substeps.SubstepLoop` holds references to that env's ``MjModel``/``MjData``.
``copy.deepcopy`` and pickling copy the wrapped env by other means: Gymnasium's MuJoCo envs are
``EzPickle`` and are rebuilt from their constructor arguments (a new model, data and no loop), other
envs are copied attribute by attribute (a copy of the loop and of its hooks comes along). Either way a
plain copy of the wrapper's attributes would keep acting on copies of the *old* model and data while
the copied env steps unprotected or unobserved.

:class:`HookedWrapper` makes the copy a wrapper built anew, from the recorded constructor arguments
(``gym.utils.RecordConstructorArgs``), around the copied inner env, so it attaches fresh hooks to the
copied env's own loop. Hooks copied along with a copied loop are stale: hooks that know how (see
:class:`StaleHook`) turn into placeholders when copied, and every rebuilt wrapper removes the
placeholders and the stale copies of its own kind of hook before attaching its own. After ``close``
the hooks are detached, and ``step``/``reset`` raise :class:`~safe_joints.LifecycleError`.
"""

from __future__ import annotations

from typing import Any

from ..core.errors import LifecycleError
from ..engine.hooks import SubstepHook

__all__ = ["HookedWrapper", "StaleHook"]


class StaleHook(SubstepHook):
    """What a hook becomes in a copy of its loop: it does nothing, and a rebuilt wrapper removes it.

    A hook class opts in with ``def __reduce__(self): return (StaleHook, ())``.
    """


class HookedWrapper:
    """Mixin for ``gym.Wrapper`` + ``RecordConstructorArgs`` subclasses that attach substep hooks.

    Subclasses implement :meth:`_detach` (remove their hooks from the loop), call :meth:`_close_hooks`
    in ``close`` and :meth:`_check_open` at the start of ``step`` and ``reset``, list in
    ``_stale_hook_types`` the hook classes of which only one can be attached per loop (a copied one of
    those is stale too), and may keep more state across copies with :meth:`_extra_state` /
    :meth:`_restore_extra_state`. The pickled state is the inner env, the constructor's keyword
    arguments, whether the wrapper was closed and the extra state; unpickling (and ``copy.deepcopy``)
    calls ``__init__`` again on the copied inner env.
    """

    _stale_hook_types: tuple[type, ...] = ()
    _closed = False

    def _detach(self) -> None:
        raise NotImplementedError

    def _close_hooks(self) -> None:
        self._detach()
        self._closed = True

    def _check_open(self, call: str) -> None:
        if self._closed:
            raise LifecycleError(f"{call}() must not be called after close() (its substep hook is detached: wrap "
                                 f"the env again). Got: a closed {type(self).__name__}")

    def __getstate__(self) -> dict[str, Any]:
        return {"env": self.env, "kwargs": dict(self._saved_kwargs), "closed": self._closed,
                "extra": self._extra_state()}

    def __setstate__(self, state: dict[str, Any]) -> None:
        env = state["env"]
        loop = getattr(env, "unwrapped", env).__dict__.get("_safe_joints_substep_loop")
        if loop is not None:
            for hook in list(loop.hooks):
                if isinstance(hook, (StaleHook, *self._stale_hook_types)):
                    loop.remove(hook)
        self.__init__(env, **state["kwargs"])
        self._restore_extra_state(state["extra"])
        if state["closed"]:  # a copy of a closed wrapper is closed too
            self._close_hooks()

    def _extra_state(self) -> dict[str, Any]:
        """State beyond the constructor arguments that a copy keeps (default: none)."""
        return {}

    def _restore_extra_state(self, extra: dict[str, Any]) -> None:
        """Apply :meth:`_extra_state`'s output to the rebuilt wrapper."""
