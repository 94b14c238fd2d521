"""The communication DAG and the virtual parent (paper Section III).

A follower with several parents tracks one *virtual parent*, their geometric
convex combination on SE(3) (Definition 2), built iteratively in the
listed order of the parents::

    g^{1..k+1} = g^{1..k} exp(lambda_k log((g^{1..k})^-1 g^{k+1}))

The virtual parent's twist
--------------------------
Lemma 1 claims the twist of ``g_G`` is the same convex combination of
the parents' twists, ``(1 - lambda) xi_1 + lambda xi_2``. Differentiating
Definition 2 shows that is exact only in special cases (equal twists *and* a
relative configuration that commutes with them, e.g. ``lambda in {0, 1}`` or
coincident parents). Writing ``h = g1^-1 g2``, ``X = log(h)^vee``:

    h_dot = h (xi_2 - Ad_{h^-1} xi_1)^
    X_dot = J_r(X)^-1 (xi_2 - Ad_{h^-1} xi_1)
    xi_12 = Ad_{exp(-lambda X)} xi_1 + lambda J_r(lambda X) X_dot

with ``J_r`` the SE(3) right Jacobian. This is the default
(``method="exact"``); ``method="linear"`` keeps the paper's form. Even for two
parents flying an exact rigid formation, the linear form gives a wrong
feed-forward (``tests/unit/test_topology.py`` shows it against numerical
differentiation), which leaves a steady slot error on two-parent followers.
The exact twist also shows that the second claim of Lemma 1, that the virtual
parent satisfies the nonholonomic constraint, holds only for the linear
approximation: a point between two parents in a turn slips sideways. Theorem 1
does not need it (``tau`` takes a general ``v_L``).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fwformation.geometry.lie import adjoint, check_matrices, check_vectors, se3_exp, se3_inv, se3_log
from fwformation.geometry.lie import se3_right_jacobian, se3_right_jacobian_inv
from fwformation.errors import TopologyError

__all__ = [
    "TopologyError",
    "agent_group_arrays",
    "Dag",
    "build_dag",
    "convex_combination",
    "convex_combination_twist",
]


@dataclass(frozen=True)
class Dag:
    """A validated communication DAG over agents ``0..N-1``.

    Attributes
    ----------
    ids : tuple of str
    parents : tuple of tuple of int
        The parents of each agent, in the listed order (the order of Definition 2).
    root : int
    order : tuple of int
        A topological order (parents before children), root first.
    level : numpy int array, shape (N,)
        0 for the root, 1 + max(parent level) otherwise.
    levels : tuple of numpy int arrays
        The agents of each level.
    """

    ids: tuple
    parents: tuple
    root: int
    order: tuple
    level: np.ndarray = field(repr=False)
    levels: tuple = field(repr=False)

    @property
    def n(self) -> int:
        """The number of agents."""
        return len(self.ids)

    def groups(self) -> list:
        """The non-root agents batched for level-by-level work: ``[(idx (n,), parents (n, M)), ...]``.

        One entry per (level, number of parents) in level order, so every
        agent's parents belong to earlier entries (or are the root).
        """
        out = []
        for lv in self.levels[1:]:
            by_m: dict = {}
            for k in lv:
                by_m.setdefault(len(self.parents[k]), []).append(int(k))
            for m, ks in sorted(by_m.items()):
                out.append((np.array(ks), np.array([self.parents[k] for k in ks], dtype=int).reshape(len(ks), m)))
        return out

    def index(self, agent_id: str) -> int:
        """The index of the agent with this id (ValueError if none)."""
        return self.ids.index(agent_id)


def _find_cycle(children: dict, nodes: list) -> list | None:
    """A cycle ``[a, b, ..., a]`` of the graph ``children``, or None; iterative (any depth)."""
    color = {u: 0 for u in nodes}  # 0 new, 1 on the current path, 2 done
    for start in nodes:
        if color[start]:
            continue
        path = [start]
        color[start] = 1
        iters = [iter(children.get(start, ()))]
        while iters:
            v = next(iters[-1], None)
            if v is None:
                color[path.pop()] = 2
                iters.pop()
                continue
            if color[v] == 1:
                return path[path.index(v):] + [v]
            if color[v] == 0:
                color[v] = 1
                path.append(v)
                iters.append(iter(children.get(v, ())))
    return None


def build_dag(ids, parents, path: str = "agents") -> Dag:
    """Build and validate the DAG from each agent's ``parents`` list.

    Parameters
    ----------
    ids : sequence of str
        Unique agent ids.
    parents : sequence of sequence of str
        ``parents[i]`` are the ids agent ``i`` listens to; exactly one agent
        (the root) has none.
    path : str
        The scenario key the agents came from, for error messages.

    Raises
    ------
    TopologyError
        Duplicate ids, unknown or repeated parents, a self loop, a cycle (named),
        no root or several roots, or an agent the root cannot reach.
    """
    ids = [str(i) for i in ids]
    parents = list(parents)
    if len(parents) != len(ids):
        raise TopologyError(path, f"{len(ids)} agents but {len(parents)} parent lists")
    seen = {}
    for k, a in enumerate(ids):
        if a in seen:
            raise TopologyError(f"{path}[{k}].id", f"duplicate agent id {a!r} (also agents[{seen[a]}])")
        seen[a] = k
    par_idx = []
    for k, plist in enumerate(parents):
        idx = []
        for j, p in enumerate(plist):
            p = str(p)
            if p not in seen:
                raise TopologyError(f"{path}[{k}].parents[{j}]", f"unknown parent {p!r}")
            if p == ids[k]:
                raise TopologyError(f"{path}[{k}].parents[{j}]", f"agent {p!r} lists itself as a parent")
            if seen[p] in idx:
                raise TopologyError(f"{path}[{k}].parents[{j}]", f"parent {p!r} listed twice")
            idx.append(seen[p])
        par_idx.append(tuple(idx))
    roots = [k for k, p in enumerate(par_idx) if not p]
    children = {k: [] for k in range(len(ids))}
    for k, p in enumerate(par_idx):
        for j in p:
            children[j].append(k)
    cyc = _find_cycle(children, list(range(len(ids))))
    if cyc:
        names = " -> ".join(ids[c] for c in cyc)
        raise TopologyError(f"{path}[{cyc[0]}].parents", f"the graph has a cycle: {names}")
    if not roots:
        raise TopologyError(path, "no root: exactly one agent must have no parents")
    if len(roots) > 1:
        names = ", ".join(ids[r] for r in roots)
        raise TopologyError(path, f"several roots ({names}): exactly one agent may have no parents")
    root = roots[0]
    # reachability from the root
    reach, todo = {root}, [root]
    while todo:
        u = todo.pop()
        for v in children[u]:
            if v not in reach:
                reach.add(v)
                todo.append(v)
    for k in range(len(ids)):
        if k not in reach:  # pragma: no cover - impossible in a DAG with one root
            raise TopologyError(f"{path}[{k}]", f"agent {ids[k]!r} is not reachable from the root")
    # levels by longest path from the root, topological order by level
    level = np.full(len(ids), -1, dtype=int)
    level[root] = 0
    order = [root]
    indeg = [len(p) for p in par_idx]
    frontier = [root]
    while frontier:
        nxt = []
        for u in frontier:
            for v in children[u]:
                indeg[v] -= 1
                level[v] = max(level[v], level[u] + 1)
                if indeg[v] == 0:
                    nxt.append(v)
        order.extend(sorted(nxt))
        frontier = nxt
    by_level = np.argsort(level, kind="stable")  # ascending agent indices within each level
    levels = tuple(np.split(by_level, np.cumsum(np.bincount(level))[:-1]))
    return Dag(tuple(ids), tuple(par_idx), root, tuple(order), level, levels)


def _check_lambdas(gs, lambdas):
    gs = check_matrices(gs, 4, "gs")
    if gs.ndim < 3:
        raise ValueError(f"gs must have shape (..., M, 4, 4), got {gs.shape}")
    lam = np.asarray(lambdas, dtype=float)
    m = gs.shape[-3]
    if lam.shape[-1:] != (m - 1,) and not (m == 1 and lam.size == 0):
        raise ValueError(f"lambdas must have shape (..., {m - 1}) for {m} parents, got {lam.shape}")
    return gs, lam


def convex_combination(gs, lambdas) -> np.ndarray:
    """Geometric convex combination of Definition 2, iterative in the given order.

    Parameters
    ----------
    gs : array, shape (..., M, 4, 4)
        The parents' configurations.
    lambdas : array, shape (..., M-1)
        Coefficients in [0, 1].

    Returns
    -------
    array, shape (..., 4, 4)
    """
    gs, lam = _check_lambdas(gs, lambdas)
    g = gs[..., 0, :, :]
    for k in range(1, gs.shape[-3]):
        x = se3_log(se3_inv(g) @ gs[..., k, :, :])
        g = g @ se3_exp(lam[..., k - 1, None] * x)
    return g


def convex_combination_twist(gs, xis, lambdas, method: str = "exact"):
    """The virtual parent ``g_G`` and its body twist ``xi_G``.

    Parameters
    ----------
    gs : array, shape (..., M, 4, 4)
        The parents' configurations.
    xis : array, shape (..., M, 6)
        The parents' body twists ``(omega, v)``.
    lambdas : array, shape (..., M-1)
    method : {"exact", "linear"}
        ``"exact"`` differentiates Definition 2 (see the module docstring);
        ``"linear"`` is the paper's Lemma 1.

    Returns
    -------
    g_G : array, shape (..., 4, 4)
    xi_G : array, shape (..., 6)
    """
    gs, lam = _check_lambdas(gs, lambdas)
    xis = check_vectors(xis, 6, "xis")
    if method not in ("exact", "linear"):
        raise ValueError(f"method must be 'exact' or 'linear', got {method!r}")
    g = gs[..., 0, :, :]
    xi = xis[..., 0, :]
    for k in range(1, gs.shape[-3]):
        lk = lam[..., k - 1, None]
        h = se3_inv(g) @ gs[..., k, :, :]
        x = se3_log(h)
        e = se3_exp(lk * x)
        if method == "exact":
            xi_h = xis[..., k, :] - np.einsum("...ij,...j->...i", adjoint(se3_inv(h)), xi)
            x_dot = np.einsum("...ij,...j->...i", se3_right_jacobian_inv(x), xi_h)
            xi = np.einsum("...ij,...j->...i", adjoint(se3_inv(e)), xi) + lk * np.einsum(
                "...ij,...j->...i", se3_right_jacobian(lk * x), x_dot
            )
        else:
            xi = (1.0 - lk) * xi + lk * xis[..., k, :]
        g = g @ e
    return g, xi


def agent_group_arrays(scenario, ks, par) -> tuple:
    """``(idx, parents, lambdas (n, M-1), p_bar (n, 3), phi_bar (n,), identity (n,))`` of a DAG group."""
    ag = [scenario.agents[k] for k in ks]
    return (
        ks,
        par,
        np.array([a.weights for a in ag], dtype=float).reshape(len(ks), par.shape[1] - 1),
        np.array([a.offset_m for a in ag], dtype=float),
        np.array([a.phi_bar_rad for a in ag], dtype=float),
        np.array([a.attitude == "identity" for a in ag]),
    )
