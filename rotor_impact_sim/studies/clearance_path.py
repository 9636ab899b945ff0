"""A clearance schedule for two independent stops: robust optima joined by a smooth path.

The input is a map of casing p2p over omega x upper clearance c_1 x lower clearance c_2, each
run from rest (studies.optimal_clearance_pairs). Two things make its plain per-omega minimum
a poor schedule for a machine whose omega moves:

- cliffs: the best cell often lies next to a clearance where the impact regime is lost or a
  violent one starts, and a command that is 1 mm off, or a body not quite in the from-rest
  state, falls off. So each cell is scored by the worst p2p of its neighbourhood (the cells
  within `neighbourhood` grid steps in c_1 and c_2, itself included): a robust optimum sits
  on a plateau.
- jumps: neighbouring omegas can have their optima far apart (c_1 and c_2 swapped, say), and
  moving the stops from one to the other on the way disturbs the motion. So the path through
  omega minimises the sum of the scores plus change_penalty x (|delta c_1| + |delta c_2|),
  by dynamic programming over all cells (exact, not greedy, and the same whichever way omega
  is swept).

change_penalty is in metres of casing p2p per metre of clearance moved: 1.0 means a 1 mm
move is worth 1 mm of p2p at one omega of the grid. No ROS and no files here.
"""

import numpy as np

DEFAULT_NEIGHBOURHOOD = 1  # grid steps in c_1 and in c_2 either side
DEFAULT_CHANGE_PENALTY = 1.0  # m of casing p2p per m of clearance moved between two omegas


def check_selection(neighbourhood, change_penalty):
    """Raise ValueError naming the problem if the selection settings are not usable."""
    if isinstance(neighbourhood, bool) or int(neighbourhood) != neighbourhood or neighbourhood < 0:
        raise ValueError(f'neighbourhood must be >= 0 grid steps, got {neighbourhood!r}')
    if not change_penalty >= 0.0:
        raise ValueError(f'change_penalty must be >= 0, got {change_penalty!r}')


def neighbourhood_worst(p2p, neighbourhood=DEFAULT_NEIGHBOURHOOD):
    """Return, per omega, the worst p2p over each cell's (2k+1) x (2k+1) neighbourhood.

    p2p: (n_omega, n_upper, n_lower) [m]; a NaN (a failed run) counts as infinitely bad.
    The neighbourhood is clipped at the edges of the grid.
    """
    p2p = np.asarray(p2p, dtype=float)
    if p2p.ndim != 3:
        raise ValueError(f'p2p must be (omega, upper, lower), got shape {p2p.shape}')
    check_selection(neighbourhood, 0.0)
    values = np.where(np.isfinite(p2p), p2p, np.inf)
    # Past the grid's edges a neighbourhood holds no further cell: reaching them is the same.
    k = min(int(neighbourhood), max(values.shape[1:] + (1,)) - 1)
    if k == 0:
        return values
    padded = np.pad(values, ((0, 0), (k, k), (k, k)), mode='edge')
    n_upper, n_lower = values.shape[1:]
    worst = np.full(values.shape, -np.inf)
    for di in range(2 * k + 1):
        for dj in range(2 * k + 1):
            worst = np.maximum(worst, padded[:, di:di + n_upper, dj:dj + n_lower])
    return worst


def smooth_path(cost, upper, lower, change_penalty=DEFAULT_CHANGE_PENALTY):
    """Return the cell (i, j) per omega minimising sum(cost) + change_penalty x moves.

    cost: (n_omega, n_upper, n_lower) [m of p2p]; upper, lower: the clearances [m] of the two
    axes; a move from (i, j) to (i', j') costs change_penalty (|upper[i'] - upper[i]| +
    |lower[j'] - lower[j]|). Returns two integer arrays (n_omega,): the upper and lower index.
    """
    cost = np.asarray(cost, dtype=float)
    upper = np.asarray(upper, dtype=float)
    lower = np.asarray(lower, dtype=float)
    if cost.ndim != 3 or cost.shape[1:] != (upper.size, lower.size):
        raise ValueError(f'cost must be (omega, {upper.size}, {lower.size}), got {cost.shape}')
    check_selection(0, change_penalty)
    if not np.all(np.isfinite(cost).any(axis=(1, 2))):
        bad = int(np.nonzero(~np.isfinite(cost).any(axis=(1, 2)))[0][0])
        raise ValueError(f'omega index {bad}: no clearance pair has a finite p2p')
    n_cells = upper.size * lower.size
    cell_upper = np.repeat(upper, lower.size)
    cell_lower = np.tile(lower, upper.size)
    move = change_penalty * (np.abs(cell_upper[:, None] - cell_upper[None, :])
                             + np.abs(cell_lower[:, None] - cell_lower[None, :]))
    flat = cost.reshape(cost.shape[0], n_cells)
    total = flat[0].copy()
    came_from = np.empty((cost.shape[0], n_cells), dtype=np.int64)
    for k in range(1, cost.shape[0]):
        via = total[:, None] + move  # [from, to]
        came_from[k] = np.argmin(via, axis=0)
        total = via[came_from[k], np.arange(n_cells)] + flat[k]
    cells = np.empty(cost.shape[0], dtype=np.int64)
    cells[-1] = int(np.argmin(total))
    for k in range(cost.shape[0] - 1, 0, -1):
        cells[k - 1] = came_from[k, cells[k]]
    return cells // lower.size, cells % lower.size
