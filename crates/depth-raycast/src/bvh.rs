//! A bounding-volume hierarchy over the bounded primitives of a scene.
//!
//! Object-median splits along the widest centroid axis keep the depth at most
//! `ceil(log2(n)) + 1`, so traversal uses a fixed-size stack and never allocates.

use nalgebra::{Point3, Vector3};

/// Leaves hold at most this many primitives.
const LEAF_SIZE: usize = 2;
/// Traversal stack depth; enough for far more primitives than fit in memory.
pub(crate) const STACK: usize = 64;

/// Absolute padding added to every primitive box (metres), so that rounding in a kernel can never
/// report a hit outside the box the broad phase tests.
const PAD_ABS: f64 = 1e-7;
/// Relative padding (times the largest coordinate magnitude): the kernels' quadratics lose
/// about `sqrt(eps) * |origin - center|` to cancellation, about 3e-8 relative.
pub(crate) const PAD_REL: f64 = 1e-6;

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Bounds {
    pub lo: Vector3<f64>,
    pub hi: Vector3<f64>,
}

impl Bounds {
    pub(crate) fn padded(lo: Point3<f64>, hi: Point3<f64>) -> Self {
        let scale = lo.coords.amax().max(hi.coords.amax());
        let pad = PAD_ABS + PAD_REL * scale;
        Self {
            lo: lo.coords.add_scalar(-pad),
            hi: hi.coords.add_scalar(pad),
        }
    }
    fn empty() -> Self {
        Self {
            lo: Vector3::repeat(f64::INFINITY),
            hi: Vector3::repeat(f64::NEG_INFINITY),
        }
    }
    fn union(&self, o: &Self) -> Self {
        Self {
            lo: self.lo.inf(&o.lo),
            hi: self.hi.sup(&o.hi),
        }
    }
    pub(crate) fn center(&self) -> Vector3<f64> {
        (self.lo + self.hi) * 0.5
    }
    pub(crate) fn half(&self) -> Vector3<f64> {
        (self.hi - self.lo) * 0.5
    }
    /// Slab test: entry distance of the ray `o + t d` (with `inv = 1/d`), or `INFINITY`.
    #[inline]
    pub(crate) fn ray_entry(
        &self,
        o: &Point3<f64>,
        inv: &Vector3<f64>,
        t_max: f64,
        margin: f64,
    ) -> f64 {
        let mut tn = 0.0f64;
        let mut tf = t_max;
        for i in 0..3 {
            let t1 = (self.lo[i] - margin - o[i]) * inv[i];
            let t2 = (self.hi[i] + margin - o[i]) * inv[i];
            tn = tn.max(t1.min(t2));
            tf = tf.min(t1.max(t2));
        }
        if tn <= tf { tn } else { f64::INFINITY }
    }
    /// Squared distance from a point to the box (0 inside).
    pub(crate) fn distance2(&self, p: &Point3<f64>) -> f64 {
        let c = p.coords.sup(&self.lo).inf(&self.hi);
        (c - p.coords).norm_squared()
    }
    pub(crate) fn overlaps(&self, o: &Self) -> bool {
        (0..3).all(|i| self.lo[i] <= o.hi[i] && o.lo[i] <= self.hi[i])
    }
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Node {
    pub bounds: Bounds,
    /// For a leaf: first index into `order`; for an inner node: index of the right child (the
    /// left child is the next node).
    pub index: u32,
    /// Number of primitives for a leaf, 0 for an inner node.
    pub count: u32,
}

/// The hierarchy: nodes in depth-first order plus the primitive order.
#[derive(Debug, Clone, Default, PartialEq)]
pub(crate) struct Bvh {
    pub nodes: Vec<Node>,
    /// Primitive indices (into the scene's list) in leaf order.
    pub order: Vec<u32>,
    /// Each primitive's own padded box, indexed by primitive index (`None`: unbounded).
    pub prim_bounds: Vec<Option<Bounds>>,
}

impl Bvh {
    pub(crate) fn build(prim_bounds: Vec<Option<Bounds>>) -> Self {
        let mut order: Vec<u32> = (0..prim_bounds.len() as u32)
            .filter(|&i| prim_bounds[i as usize].is_some())
            .collect();
        let mut nodes = Vec::with_capacity(2 * order.len().max(1));
        if !order.is_empty() {
            let n = order.len();
            build_rec(&prim_bounds, &mut order, 0, n, &mut nodes);
        }
        Self {
            nodes,
            order,
            prim_bounds,
        }
    }

    /// Replaces one primitive's box and refits every node (structure kept).
    pub(crate) fn refit(&mut self, index: usize, bounds: Bounds) {
        self.prim_bounds[index] = Some(bounds);
        for i in (0..self.nodes.len()).rev() {
            let node = self.nodes[i];
            let b = if node.count > 0 {
                let s = node.index as usize;
                self.order[s..s + node.count as usize]
                    .iter()
                    .filter_map(|&p| self.prim_bounds[p as usize])
                    .fold(Bounds::empty(), |a, b| a.union(&b))
            } else {
                self.nodes[i + 1]
                    .bounds
                    .union(&self.nodes[node.index as usize].bounds)
            };
            self.nodes[i].bounds = b;
        }
    }

    /// Front-to-back traversal for a ray: `entry(bounds, best)` gives a node's entry distance
    /// (`INFINITY` to prune), `visit(prim)` tests a primitive and returns the best distance so far.
    #[inline]
    pub(crate) fn traverse_ordered(
        &self,
        mut best: f64,
        entry: impl Fn(&Bounds, f64) -> f64,
        mut visit: impl FnMut(u32) -> f64,
    ) {
        if self.nodes.is_empty() || entry(&self.nodes[0].bounds, best) > best {
            return;
        }
        // (node, entry distance) pairs.
        let mut stack = [(0u32, 0.0f64); STACK];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let (ni, t_in) = stack[sp];
            if t_in > best {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                let s = node.index as usize;
                for &p in &self.order[s..s + node.count as usize] {
                    best = visit(p);
                }
            } else if sp + 2 <= STACK {
                let (l, r) = (ni + 1, node.index);
                let tl = entry(&self.nodes[l as usize].bounds, best);
                let tr = entry(&self.nodes[r as usize].bounds, best);
                // Push the farther child first so the nearer one is tested first.
                let (near, far) = if tl <= tr {
                    ((l, tl), (r, tr))
                } else {
                    ((r, tr), (l, tl))
                };
                if far.1 <= best {
                    stack[sp] = far;
                    sp += 1;
                }
                if near.1 <= best {
                    stack[sp] = near;
                    sp += 1;
                }
            }
        }
    }

    /// Visits every primitive whose node boxes pass `accept` (depth first).
    #[inline]
    pub(crate) fn traverse(
        &self,
        mut accept: impl FnMut(&Bounds) -> bool,
        mut visit: impl FnMut(u32),
    ) {
        if self.nodes.is_empty() {
            return;
        }
        let mut stack = [0u32; STACK];
        let mut sp = 1usize;
        while sp > 0 {
            sp -= 1;
            let node = &self.nodes[stack[sp] as usize];
            if !accept(&node.bounds) {
                continue;
            }
            if node.count > 0 {
                let s = node.index as usize;
                for &p in &self.order[s..s + node.count as usize] {
                    visit(p);
                }
            } else if sp + 2 <= STACK {
                let me = stack[sp];
                stack[sp] = node.index;
                stack[sp + 1] = me + 1;
                sp += 2;
            }
        }
    }
}

fn build_rec(
    pb: &[Option<Bounds>],
    order: &mut [u32],
    start: usize,
    end: usize,
    nodes: &mut Vec<Node>,
) -> usize {
    let me = nodes.len();
    let items = &mut order[start..end];
    let bounds = items
        .iter()
        .filter_map(|&i| pb[i as usize])
        .fold(Bounds::empty(), |a, b| a.union(&b));
    nodes.push(Node {
        bounds,
        index: start as u32,
        count: items.len() as u32,
    });
    if items.len() <= LEAF_SIZE {
        return me;
    }
    // Widest centroid axis.
    let (mut clo, mut chi) = (
        Vector3::repeat(f64::INFINITY),
        Vector3::repeat(f64::NEG_INFINITY),
    );
    for &i in items.iter() {
        let c = pb[i as usize].map_or(Vector3::zeros(), |b| b.center());
        clo = clo.inf(&c);
        chi = chi.sup(&c);
    }
    let ext = chi - clo;
    let axis = if ext.x >= ext.y && ext.x >= ext.z {
        0
    } else if ext.y >= ext.z {
        1
    } else {
        2
    };
    let mid = items.len() / 2;
    items.select_nth_unstable_by(mid, |&a, &b| {
        let ca = pb[a as usize].map_or(0.0, |x| x.center()[axis]);
        let cb = pb[b as usize].map_or(0.0, |x| x.center()[axis]);
        ca.total_cmp(&cb).then(a.cmp(&b))
    });
    build_rec(pb, order, start, start + mid, nodes);
    let right = build_rec(pb, order, start + mid, end, nodes);
    nodes[me].count = 0;
    nodes[me].index = right as u32;
    me
}
