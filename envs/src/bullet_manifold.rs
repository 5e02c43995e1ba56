//! Bullet's persistent contact manifold for a capsule on a plane, as a rapier contact hook.
//!
//! PyBullet quirk: Bullet's convex–plane algorithm (`btConvexPlaneCollisionAlgorithm`, which a
//! capsule on PyBullet's floor plane goes through) finds one point per physics substep, the
//! capsule's deepest (the lower end's hemisphere, straight below its centre), and adds it to the
//! pair's `btPersistentManifold` when it is closer than the contact threshold; the manifold keeps
//! its earlier points, each fixed on both bodies, until it drifts beyond the threshold along the
//! normal or sideways (`refreshContactPoints`). A foot that lands heel first therefore has one
//! point until its toe is the deepest, then two; a foot lifting off its toe keeps the heel's point
//! until that point is a threshold above the floor. rapier instead puts a point at each end of
//! the capsule's segment that is within reach, on every substep: a heel 2 mm above the floor
//! already pushes back while Bullet lets it sink 3 mm and then stops it harder (measured along
//! a trained Walker2D gait, `docs/fidelity.md`).
//!
//! [`BulletManifolds`] replaces a capsule–half-space pair's solver contacts with the points of
//! such a manifold, kept per collider pair across substeps; every other pair keeps rapier's
//! points within its threshold ([`crate::physics::contact_threshold_user_data`]).

use crate::physics::collider_contact_threshold;
use rapier3d::prelude::*;
use std::sync::Mutex;

/// Bullet's `MANIFOLD_CACHE_SIZE`.
const MANIFOLD_CAPACITY: usize = 4;

/// One point of a Bullet manifold.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ManifoldPoint {
    /// The point on the capsule, in its collider's frame (Bullet's `m_localPointA`).
    local_on_capsule: Vector,
    /// The point on the plane, world frame (Bullet's `m_localPointB` of the static plane).
    on_plane: Vector,
    /// Signed gap along the plane's normal at the last refresh (Bullet's `m_distance1`).
    distance: Real,
}

/// The manifold of one collider pair.
#[derive(Debug, Clone)]
struct PairManifold {
    capsule: ColliderHandle,
    plane: ColliderHandle,
    /// The substep that last refreshed it: a pair that was not seen in the substep before has
    /// left the broad phase, and Bullet drops a manifold with its pair.
    refreshed_at: u64,
    points: Vec<ManifoldPoint>,
}

#[derive(Debug, Default)]
struct Manifolds {
    substep: u64,
    pairs: Vec<PairManifold>,
}

/// The contact hook keeping Bullet's manifolds (module docs). Call [`BulletManifolds::begin_substep`]
/// before every rapier step.
#[derive(Debug, Default)]
pub struct BulletManifolds {
    // The hook is called through `&self`; one step runs on one thread, so the lock is never
    // contended.
    state: Mutex<Manifolds>,
}

/// A capsule in world coordinates: its segment's end points and radius.
struct WorldCapsule {
    from: Vector,
    to: Vector,
    radius: Real,
}

/// A plane: unit normal and offset (`normal · x = offset` on it).
struct WorldPlane {
    normal: Vector,
    offset: Real,
}

impl BulletManifolds {
    /// Marks the start of a substep (manifolds not refreshed in the last one are dropped).
    pub fn begin_substep(&mut self) {
        let state = self.state.get_mut().unwrap_or_else(|e| e.into_inner());
        state.substep += 1;
        let current = state.substep;
        state.pairs.retain(|pair| pair.refreshed_at + 1 >= current);
    }
}

/// `btPersistentManifold::sortCachedPoints`: which of the four points `new` replaces, the one
/// whose replacement leaves the largest area, never the deepest.
fn replaced_point(points: &[ManifoldPoint], new: &ManifoldPoint) -> usize {
    let mut deepest = None;
    let mut deepest_distance = new.distance;
    for (i, p) in points.iter().enumerate() {
        if p.distance < deepest_distance {
            deepest = Some(i);
            deepest_distance = p.distance;
        }
    }
    let local = |i: usize| points[i].local_on_capsule;
    let new_local = new.local_on_capsule;
    let area = |keep: [usize; 3]| {
        let a = new_local - local(keep[0]);
        let b = local(keep[2]) - local(keep[1]);
        a.cross(b).length_squared()
    };
    let areas = [
        [1, 2, 3], // replacing 0: (new − p1) × (p3 − p2)
        [0, 2, 3], // replacing 1: (new − p0) × (p3 − p2)
        [0, 1, 3], // replacing 2: (new − p0) × (p3 − p1)
        [0, 1, 2], // replacing 3: (new − p0) × (p2 − p1)
    ]
    .map(area);
    let mut best = 0;
    let mut best_area = Real::NEG_INFINITY;
    for (i, &a) in areas.iter().enumerate() {
        let a = if Some(i) == deepest { 0.0 } else { a };
        if a > best_area {
            best = i;
            best_area = a;
        }
    }
    best
}

impl PairManifold {
    /// One substep of Bullet's convex–plane collision on this pair: the capsule's deepest point
    /// added when within `threshold` (replacing a point within `threshold` of it on the
    /// capsule), then every point refreshed and those that drifted beyond `threshold` removed.
    fn update(
        &mut self,
        capsule: &WorldCapsule,
        capsule_pose: &Pose,
        plane: &WorldPlane,
        threshold: Real,
    ) {
        let n = plane.normal;
        // Bullet's capsule support in −n: the end whose centre is lower, the `to` end on a tie
        // (`btCapsuleShape::localGetSupportingVertexWithoutMargin` keeps the first maximum, its
        // +half-height end), then the radius (its margin) along −n.
        let end = if n.dot(capsule.from) < n.dot(capsule.to) {
            capsule.from
        } else {
            capsule.to
        };
        let deepest = end - n * capsule.radius;
        let distance = n.dot(deepest) - plane.offset;
        if distance < threshold {
            let new = ManifoldPoint {
                local_on_capsule: capsule_pose.inverse_transform_point(deepest),
                on_plane: deepest - n * distance,
                distance,
            };
            // `getCacheEntry`: the nearest point on the capsule within the threshold.
            let mut nearest = None;
            let mut nearest_distance = threshold * threshold;
            for (i, p) in self.points.iter().enumerate() {
                let d = (p.local_on_capsule - new.local_on_capsule).length_squared();
                if d < nearest_distance {
                    nearest = Some(i);
                    nearest_distance = d;
                }
            }
            match nearest {
                Some(i) => self.points[i] = new,
                None if self.points.len() == MANIFOLD_CAPACITY => {
                    let i = replaced_point(&self.points, &new);
                    self.points[i] = new;
                }
                None => self.points.push(new),
            }
        }
        // `refreshContactPoints`, from the last point to the first, removal swapping the last
        // (already refreshed) point into the gap: the solver's order is the manifold's.
        let mut i = self.points.len();
        while i > 0 {
            i -= 1;
            let p = &mut self.points[i];
            let on_capsule = *capsule_pose * p.local_on_capsule;
            p.distance = n.dot(on_capsule - p.on_plane);
            let sideways = p.on_plane - (on_capsule - n * p.distance);
            if p.distance > threshold || sideways.length_squared() > threshold * threshold {
                self.points.swap_remove(i);
            }
        }
    }
}

impl PhysicsHooks for BulletManifolds {
    fn modify_solver_contacts(&self, context: &mut ContactModificationContext) {
        let threshold = collider_contact_threshold(context.colliders, context.collider1).max(
            collider_contact_threshold(context.colliders, context.collider2),
        );
        let (h1, h2) = (context.collider1, context.collider2);
        let ModifiableContacts::Rigid(manifold) = &mut context.contacts else {
            return;
        };
        let (c1, c2) = (&context.colliders[h1], &context.colliders[h2]);
        let (capsule_handle, capsule_collider, shape, plane_handle, plane_collider, halfspace) =
            match (c1.shape().as_capsule(), c2.shape().as_halfspace()) {
                (Some(shape), Some(halfspace)) => (h1, c1, shape, h2, c2, halfspace),
                _ => match (c2.shape().as_capsule(), c1.shape().as_halfspace()) {
                    (Some(shape), Some(halfspace)) => (h2, c2, shape, h1, c1, halfspace),
                    _ => {
                        manifold.solver_contacts.retain(|c| c.dist <= threshold);
                        return;
                    }
                },
            };
        let capsule_is_first = capsule_handle == h1;
        let capsule_pose = *capsule_collider.position();
        let capsule = WorldCapsule {
            from: capsule_pose * shape.segment.a,
            to: capsule_pose * shape.segment.b,
            radius: shape.radius,
        };
        let plane_pose = plane_collider.position();
        let normal = plane_pose.rotation * halfspace.normal;
        let plane = WorldPlane {
            normal,
            offset: normal.dot(plane_pose.translation),
        };

        let mut state = self.state.lock().unwrap_or_else(|e| e.into_inner());
        let substep = state.substep;
        let index = match state
            .pairs
            .iter()
            .position(|p| p.capsule == capsule_handle && p.plane == plane_handle)
        {
            Some(i) => i,
            None => {
                state.pairs.push(PairManifold {
                    capsule: capsule_handle,
                    plane: plane_handle,
                    refreshed_at: substep,
                    points: Vec::with_capacity(MANIFOLD_CAPACITY),
                });
                state.pairs.len() - 1
            }
        };
        let pair = &mut state.pairs[index];
        if pair.refreshed_at == substep && !pair.points.is_empty() {
            // A second manifold of the same pair in one substep: the points are already given.
            manifold.solver_contacts.clear();
            return;
        }
        pair.update(&capsule, &capsule_pose, &plane, threshold);
        pair.refreshed_at = substep;

        // rapier's solver contacts serve as templates: each carries the index of a manifold point
        // whose slot holds that contact's lever arms and impulses, so a point of ours needs a
        // slot of its own. rapier has a point at each end of the segment within reach, Bullet's
        // points sit on those ends, so there are as many slots as points but for a capsule
        // rolling on one end (Bullet then keeping two points on it): the extra ones are dropped.
        let Some(&template) = manifold.solver_contacts.first() else {
            return;
        };
        let slots = manifold.manifold.points.len();
        manifold.solver_contacts.clear();
        for (slot, p) in pair.points.iter().take(slots).enumerate() {
            let on_capsule = capsule_pose * p.local_on_capsule;
            let mut contact = template;
            contact.contact_id = [slot as u32 | (template.contact_id[0] & NEW_CONTACT_BIT)];
            if capsule_is_first {
                contact.anchor1 = on_capsule;
                contact.anchor2 = p.on_plane;
            } else {
                contact.anchor1 = p.on_plane;
                contact.anchor2 = on_capsule;
            }
            contact.dist = p.distance;
            manifold.solver_contacts.push(contact);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point(x: Real, z: Real, distance: Real) -> ManifoldPoint {
        ManifoldPoint {
            local_on_capsule: Vector::new(x, 0.0, z),
            on_plane: Vector::new(x, 0.0, 0.0),
            distance,
        }
    }

    const FLOOR: WorldPlane = WorldPlane {
        normal: Vector::Z,
        offset: 0.0,
    };

    /// A 0.2 m capsule of radius 0.05 along x, tilted by `pitch` about y around its middle,
    /// the middle `height` above the floor; its collider frame at the middle.
    fn capsule(pitch: Real, height: Real) -> (WorldCapsule, Pose) {
        let pose = Pose::from_parts(
            Vector::new(0.0, 0.0, height),
            Rotation::from_rotation_y(pitch),
        );
        let capsule = WorldCapsule {
            from: pose * Vector::new(-0.1, 0.0, 0.0),
            to: pose * Vector::new(0.1, 0.0, 0.0),
            radius: 0.05,
        };
        (capsule, pose)
    }

    fn pair() -> PairManifold {
        PairManifold {
            capsule: ColliderHandle::invalid(),
            plane: ColliderHandle::invalid(),
            refreshed_at: 0,
            points: Vec::new(),
        }
    }

    /// Invariant: as Bullet's, a landing capsule gets one point per substep, its deepest: a heel
    /// touching first has one point though the toe is within the threshold too; the toe's point
    /// joins only once the toe is the deepest, and the heel's stays while it is within reach.
    #[test]
    fn a_landing_capsule_gains_its_points_one_at_a_time() {
        let threshold = 0.005;
        let mut manifold = pair();
        // Heel (x = −0.1) 1 mm above the floor, toe 3 mm: only the heel.
        let heel_down: Real = -(0.01_f32).asin();
        let (c, pose) = capsule(heel_down, 0.05 + 0.002);
        manifold.update(&c, &pose, &FLOOR, threshold);
        assert_eq!(manifold.points.len(), 1);
        assert!((pose * manifold.points[0].local_on_capsule).x < -0.09);
        // The toe dips below the heel: its point joins, the heel's (1.3 mm up) stays.
        let (c, pose) = capsule(0.003, 0.05 + 0.001);
        manifold.update(&c, &pose, &FLOOR, threshold);
        assert_eq!(manifold.points.len(), 2);
        let xs: Vec<Real> = manifold
            .points
            .iter()
            .map(|p| (pose * p.local_on_capsule).x)
            .collect();
        assert!(xs[0] < -0.09 && xs[1] > 0.09, "{xs:?}");
        assert!((manifold.points[0].distance - 0.0013).abs() < 1e-4);
        // Lifted 1 cm: both points are beyond the threshold and gone.
        let (c, pose) = capsule(0.0, 0.05 + 0.01);
        manifold.update(&c, &pose, &FLOOR, threshold);
        assert!(manifold.points.is_empty());
    }

    /// Invariant: a point is removed once the capsule slid along the floor by more than the
    /// threshold under it, though it still touches; the deepest point, found anew each substep,
    /// slides along in place.
    #[test]
    fn a_sliding_point_breaks() {
        let threshold = 0.005;
        let mut manifold = pair();
        let (c, pose) = capsule(-0.005, 0.0499);
        manifold.update(&c, &pose, &FLOOR, threshold);
        let (c, pose) = capsule(0.005, 0.0499);
        manifold.update(&c, &pose, &FLOOR, threshold);
        assert_eq!(manifold.points.len(), 2, "heel and toe");
        let toe_before = manifold.points[1].on_plane;
        let slid = Pose::from_translation(Vector::new(0.006, 0.0, 0.0)) * pose;
        let c = WorldCapsule {
            from: slid * Vector::new(-0.1, 0.0, 0.0),
            to: slid * Vector::new(0.1, 0.0, 0.0),
            radius: 0.05,
        };
        manifold.update(&c, &slid, &FLOOR, threshold);
        assert_eq!(manifold.points.len(), 1, "the heel's point broke");
        let toe = manifold.points[0];
        assert!((slid * toe.local_on_capsule).x > 0.09);
        assert!((toe.on_plane - toe_before).x > 0.0059);
    }

    /// Invariant: with four points the new one replaces the point Bullet's `sortCachedPoints`
    /// picks, the largest of its four cross products, and never the deepest point.
    #[test]
    fn a_full_manifold_never_drops_its_deepest_point() {
        let mut square = [
            point(0.0, 0.0, 0.0),
            point(1.0, 0.0, 0.0),
            point(1.0, 1.0, 0.0),
            point(0.0, 1.0, 0.0),
        ];
        let new = point(0.9, 0.1, 0.0);
        // |(new − p1) × (p3 − p2)|² = 0.01, |(new − p0) × (p3 − p2)|² = 0.01,
        // |(new − p0) × (p3 − p1)|² = 1, |(new − p0) × (p2 − p1)|² = 0.81.
        assert_eq!(replaced_point(&square, &new), 2);
        square[2].distance = -0.001;
        assert_eq!(replaced_point(&square, &new), 3);
        // A new point deeper than every kept one protects none of them.
        let deeper = ManifoldPoint {
            distance: -0.01,
            ..new
        };
        assert_eq!(replaced_point(&square, &deeper), 2);
    }
}
