r"""The paper's redundancy resolution: augmented projection with smooth gains (eqs. 14, 21).

With the main task ``J x = rhs`` (for the paper ``J = J~``, ``rhs = G^T (v~_od + K_o e~_o)``),
secondary tasks ``(J_h, e_h, K_h)`` of gains ``rho_h`` (``h = 1..m``), and a cost ``C`` whose
gradient is descended with gain ``k_grad``, the law is

.. math::

    x = J^+ \mathrm{rhs}
        + \sum_{h=1}^{m} N(J^A_h)\, J_h^+\, \rho_h K_h e_h
        - k_\mathrm{grad}\, N(J^A_{m+1})\, \nabla C,
    \qquad J^A_h = [J; J_1; \dots; J_{h-1}],\quad N(A) = I - A^+ A,

``variant="paper"`` (eq. 14 with the gradient term of eq. 21; the augmented projection of
Antonelli, "Stability analysis for prioritized closed-loop inverse kinematic algorithms").
Each secondary term lies in the null space of its augmented Jacobian, so it never disturbs
the main task or a higher secondary task, but a lower task only tracks its error when its
Jacobian is independent of the ones above it.

``variant="successive"`` (the default) is the recursive, priority-consistent form
(Siciliano-Slotine): with ``x_0 = J^+ rhs`` and ``N_0 = N(J)``,

.. math::

    x_h = x_{h-1} + \rho_h\, (J_h N_{h-1})^+ (K_h e_h - J_h x_{h-1}),
    \qquad N_h = N(J^A_{h+1}),

and the gradient term ``- k_grad N_m grad C``. (Tasks with ``in_stack=False`` are skipped
when the augmented Jacobians are built.) Its term ``h`` also lies in ``null(J^A_h)``
(the range of ``(J_h N_{h-1})^+`` is inside the range of ``N_{h-1}``), and it compensates
what the higher terms already do along ``J_h``, so a task is tracked exactly whenever it
is compatible with the ones above it. Both variants coincide when the task Jacobians have
mutually orthogonal row spaces.

Pseudo-inverses. ``A^+ = V diag(s_i / (s_i^2 + lambda^2)) U^T`` over the singular values
``s_i > sv_threshold`` (absolute cutoff; the others are dropped), ``lambda = damping``
(0 by default: the thresholded Moore-Penrose inverse). The null-space projectors use the
undamped, thresholded inverse, so ``N(A) = I - V_r V_r^T`` is an exact orthogonal projector
with ``V_r`` the right singular vectors of the kept singular values.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .._validate import as_matrix, as_scalar, as_vector
from ..errors import InvalidInput

FloatArray = NDArray[np.float64]

VARIANTS = ("successive", "paper")


@dataclass(frozen=True)
class SecondaryTask:
    """A secondary task ``J_h x -> K_h e_h`` of gain ``rho_h`` (section IV-B).

    Attributes:
        J: Task Jacobian ``J_h``, shape ``(k_h, n)``.
        e: Task error ``e_h``, shape ``(k_h,)``.
        K: Gain ``K_h``: a scalar, a vector (diagonal) or a ``(k_h, k_h)`` matrix.
        rho: Smooth activation gain ``rho_h`` in ``[0, 1]``.
        name: Label.
        in_stack: Whether ``J_h`` joins the augmented Jacobians of the tasks below it (and
            of the gradient term). A task being removed (fading out with its ``rho``) is
            no longer in the stack: its term still acts, but it stops blocking the others.
    """

    J: ArrayLike
    e: ArrayLike
    K: float | ArrayLike = 1.0
    rho: float = 1.0
    name: str = ""
    in_stack: bool = True


@dataclass(frozen=True)
class ProjectionResult:
    """Output of :meth:`AugmentedProjection.compute`.

    Attributes:
        x: The command ``x`` (joint rates), the sum of all terms.
        main_term: ``J^+ rhs``.
        secondary_terms: One term per secondary task, in order (including ``rho_h``).
        gradient_term: ``- k_grad N(J^A_{m+1}) grad C`` (zeros without a gradient).
    """

    x: FloatArray
    main_term: FloatArray
    secondary_terms: tuple[FloatArray, ...]
    gradient_term: FloatArray


class AugmentedProjection:
    """The augmented-projection law (eqs. 14, 21); see the module docstring for the math.

    Args:
        variant: ``"successive"`` (default, priority-consistent recursion) or ``"paper"``
            (eq. 14 literally: ``sum_h N(J^A_h) J_h^+ rho_h K_h e_h``).
        damping: Damping ``lambda`` of the task pseudo-inverses (0: none).
        sv_threshold: Absolute singular-value cutoff of every pseudo-inverse and projector.

    Raises:
        InvalidInput: on an unknown variant or a negative parameter.
    """

    def __init__(
        self, variant: str = "successive", damping: float = 0.0, sv_threshold: float = 1e-6
    ) -> None:
        if variant not in VARIANTS:
            raise InvalidInput(f"unknown projection variant {variant!r} (known: paper, successive)")
        self.variant = variant
        self.damping = as_scalar("damping", damping, nonnegative=True)
        self.sv_threshold = as_scalar("sv_threshold", sv_threshold, nonnegative=True)

    # ------------------------------------------------------------------ linear algebra
    def pinv(self, A: ArrayLike) -> FloatArray:
        """Damped, thresholded pseudo-inverse ``V diag(s/(s^2 + lambda^2)) U^T`` (s > cutoff)."""
        A_arr = np.asarray(A, dtype=np.float64)
        if A_arr.size == 0:
            return np.zeros((A_arr.shape[1], A_arr.shape[0]))
        U, s, Vt = np.linalg.svd(A_arr, full_matrices=False)
        keep = s > self.sv_threshold
        inv = np.zeros_like(s)
        inv[keep] = s[keep] / (s[keep] ** 2 + self.damping**2)
        return (Vt.T * inv) @ U.T

    def null_projector(self, A: ArrayLike) -> FloatArray:
        """Orthogonal projector ``N(A) = I - A^+ A`` onto ``null(A)`` (undamped, thresholded)."""
        A_arr = np.asarray(A, dtype=np.float64)
        n = A_arr.shape[1]
        if A_arr.shape[0] == 0:
            return np.eye(n)
        _, s, Vt = np.linalg.svd(A_arr, full_matrices=False)
        Vr = Vt[s > self.sv_threshold]
        return np.eye(n) - Vr.T @ Vr

    # ------------------------------------------------------------------ the law
    def compute(
        self,
        J: ArrayLike,
        rhs: ArrayLike,
        tasks: Sequence[SecondaryTask] = (),
        gradient: ArrayLike | None = None,
        k_grad: float = 0.0,
    ) -> ProjectionResult:
        """Evaluate the law (eq. 14 with eq. 21's gradient term, or its successive form).

        Args:
            J: Main-task Jacobian, shape ``(k, n)`` (always the first block of ``J^A_h``).
            rhs: Main-task right-hand side, shape ``(k,)``.
            tasks: Secondary tasks in decreasing priority.
            gradient: ``grad C`` at the current configuration, shape ``(n,)``, or None.
            k_grad: Gain of the gradient term.

        Returns:
            The :class:`ProjectionResult` (command and each term).

        Raises:
            InvalidInput: on inconsistent shapes or non-finite entries.
        """
        J_arr = as_matrix("J", J, (None, None))
        n = J_arr.shape[1]
        rhs_arr = as_vector("rhs", rhs, J_arr.shape[0])
        parsed = [self._parse(task, n, i) for i, task in enumerate(tasks)]
        k_grad = as_scalar("k_grad", k_grad)
        grad = np.zeros(n) if gradient is None else as_vector("gradient", gradient, n)

        main = self.pinv(J_arr) @ rhs_arr
        x = main.copy()
        terms: list[FloatArray] = []
        augmented = J_arr
        N = self.null_projector(augmented)
        for (J_h, target, rho), task in zip(parsed, tasks):
            if self.variant == "paper":
                term = rho * (N @ (self.pinv(J_h) @ target))
            else:
                term = rho * (self.pinv(J_h @ N) @ (target - J_h @ x))
            terms.append(term)
            x = x + term
            if task.in_stack:
                augmented = np.vstack([augmented, J_h])
                N = self.null_projector(augmented)
        gradient_term = -k_grad * (N @ grad)
        x = x + gradient_term
        return ProjectionResult(
            x=x, main_term=main, secondary_terms=tuple(terms), gradient_term=gradient_term
        )

    @staticmethod
    def _parse(task: SecondaryTask, n: int, index: int) -> tuple[FloatArray, FloatArray, float]:
        label = task.name or f"task {index}"
        J_h = as_matrix(f"{label}.J", task.J, (None, n))
        e_h = as_vector(f"{label}.e", task.e, J_h.shape[0])
        K = np.asarray(task.K, dtype=np.float64)
        if K.ndim == 0 or K.ndim == 1:
            if K.ndim == 1 and K.shape[0] != e_h.shape[0]:
                raise InvalidInput(f"{label}.K must have length {e_h.shape[0]}, got {K.shape}")
            target = K * e_h
        elif K.shape == (e_h.shape[0], e_h.shape[0]):
            target = K @ e_h
        else:
            raise InvalidInput(f"{label}.K has shape {K.shape}, expected scalar, vector or square")
        if not np.all(np.isfinite(target)):
            raise InvalidInput(f"{label}.K must be finite")
        rho = as_scalar(f"{label}.rho", task.rho, nonnegative=True)
        return J_h, target, rho
