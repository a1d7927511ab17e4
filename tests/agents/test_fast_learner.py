"""The learner's shortcuts change no result: the compiled sum tree gives, bit for bit, what the code
it replaced gives.

The reference is kept here, not in the package: :class:`ReferenceSumTree` is the numpy sum tree the
compiled kernels replaced (verbatim).
"""

import pickle

import numpy as np
import pytest

from levelk_sumo.agents import SumTree


class ReferenceSumTree(SumTree):
    """The numpy sum tree from before the compiled kernels (update / find as they were)."""

    def update(self, indices, values):
        idx = self._check_indices(indices)
        vals = np.broadcast_to(np.asarray(values, dtype=np.float64).ravel(), idx.shape)
        if idx.size == 0:
            return
        if not np.all(np.isfinite(vals)) or np.any(vals < 0):
            raise ValueError("SumTree values must be finite and non-negative")
        if idx.size == 1:
            self._update_one(int(idx[0]) + self._leaf0, float(vals[0]))
            return
        nodes = idx + self._leaf0
        self._sum[nodes] = vals
        self._min[nodes] = np.where(vals > 0, vals, np.inf)
        nodes = nodes[nodes > 0]
        while nodes.size:
            nodes = (nodes - 1) // 2
            if nodes.size > 1:
                nodes = np.unique(nodes)
            left = 2 * nodes + 1
            self._sum[nodes] = self._sum[left] + self._sum[left + 1]
            self._min[nodes] = np.minimum(self._min[left], self._min[left + 1])
            nodes = nodes[nodes > 0]

    def _update_one(self, node, value):
        s, m = self._sum, self._min
        s[node] = value
        m[node] = value if value > 0 else np.inf
        while node > 0:
            node = (node - 1) // 2
            left = 2 * node + 1
            s[node] = s[left] + s[left + 1]
            m[node] = min(m[left], m[left + 1])

    def find(self, values):
        v = np.array(values, dtype=np.float64).ravel()
        node = np.zeros(v.shape, dtype=np.int64)
        active = np.arange(v.size) if self._leaf0 > 0 else np.zeros(0, dtype=np.int64)
        while active.size:
            cur = node[active]
            left = 2 * cur + 1
            lsum = self._sum[left]
            rsum = self._sum[left + 1]
            q = v[active]
            go_right = (q >= lsum) & (rsum > 0)
            v[active] = np.where(go_right, q - lsum, q)
            cur = np.where(go_right, left + 1, left)
            node[active] = cur
            active = active[cur < self._leaf0]
        return node - self._leaf0


def rebuilt(tree):
    """The sum and min trees computed afresh from the leaves, bottom up."""
    s, m = tree._sum.copy(), tree._min.copy()
    for node in range(tree._leaf0 - 1, -1, -1):
        s[node] = s[2 * node + 1] + s[2 * node + 2]
        m[node] = min(m[2 * node + 1], m[2 * node + 2])
    return s, m


# ---------------------------------------------------------------- the sum tree


@pytest.mark.parametrize("capacity", [1, 2, 3, 5, 7, 12, 100, 1000, 4097])
def test_the_compiled_sum_tree_is_the_numpy_one_bit_for_bit(capacity):
    """Random updates (batches with duplicate indices, zeros, broadcast scalars, values over many
    magnitudes) leave the same trees, and queries and draws find the same leaves."""
    rng = np.random.default_rng(capacity)
    tree, ref = SumTree(capacity), ReferenceSumTree(capacity)
    order_matters = False
    for step in range(150):
        k = int(rng.choice([1, 2, 3, 32, 64]))
        idx = rng.integers(0, capacity, k)
        if k > 1 and step % 3 == 0:
            idx[-1] = idx[0]  # a duplicate: the last value wins
        vals = np.exp(rng.uniform(-12, 6, k)) * (rng.random(k) > 0.15)
        if step % 7 == 0:
            vals = np.array([float(vals[0])])  # one value for every index
        tree.update(idx, vals)
        ref.update(idx, vals)
        assert np.array_equal(tree._sum, ref._sum) and np.array_equal(tree._min, ref._min), step
        s, m = rebuilt(tree)
        assert np.array_equal(tree._sum, s) and np.array_equal(tree._min, m), step
        if tree.total > 0:
            leaves = tree._sum[tree._leaf0:]
            bounds = np.cumsum(leaves)
            queries = np.concatenate([rng.uniform(0, tree.total, 64), [0.0, np.nextafter(tree.total, 0.0)],
                                      bounds[:-1], np.nextafter(bounds[:-1], 0.0)])
            assert np.array_equal(tree.find(queries), ref.find(queries)), step
            for stratified in (True, False):
                seed = int(rng.integers(1 << 30))
                drawn = tree.sample(32, rng=np.random.default_rng(seed), stratified=stratified)
                assert np.array_equal(drawn, ref.sample(32, rng=np.random.default_rng(seed), stratified=stratified))
                assert np.all(leaves[drawn] > 0)
            order_matters |= bounds[-1] != tree.total
    if capacity >= 100:  # the data tell summation orders apart: a wrong order would have shown
        assert order_matters


def test_the_compiled_sum_tree_rejects_bad_input_and_then_is_unchanged():
    tree = SumTree(6)
    tree.update([0, 3, 5], [1.0, 2.0, 3.0])
    before = tree._sum.copy(), tree._min.copy()
    for idx, vals, error in [([1, 6], [1.0, 1.0], IndexError), ([-1], [1.0], IndexError),
                             ([1, 2], [1.0, -1.0], ValueError), ([2], [np.nan], ValueError),
                             ([2], [np.inf], ValueError), ([1, 2, 3], [1.0, 2.0], ValueError),
                             ([9, 2, 3], [1.0, 2.0], IndexError)]:
        with pytest.raises(error):
            tree.update(idx, vals)
        assert np.array_equal(tree._sum, before[0]) and np.array_equal(tree._min, before[1])
    tree.update([], [])
    assert np.array_equal(tree._sum, before[0])


def test_a_sum_tree_pickled_before_the_kernels_resumes():
    """The tree keeps the attributes it had (a checkpoint's buffer unpickles into them): a tree restored
    from the state the numpy code pickled goes on updating and sampling as that code does."""
    rng = np.random.default_rng(0)
    old = ReferenceSumTree(37)
    old.update(np.arange(37), rng.random(37))
    state = pickle.loads(pickle.dumps(old.__dict__))
    assert set(state) == set(SumTree(37).__dict__) == {"capacity", "_leaf0", "_sum", "_min"}
    tree = SumTree.__new__(SumTree)
    tree.__dict__.update(state)
    for _ in range(20):
        idx, vals = rng.integers(0, 37, 32), rng.random(32)
        tree.update(idx, vals)
        old.update(idx, vals)
        assert np.array_equal(tree._sum, old._sum) and np.array_equal(tree._min, old._min)
        assert np.array_equal(tree.sample(16, rng=np.random.default_rng(1)), old.sample(16, rng=np.random.default_rng(1)))
