//! Formations: a neighbour graph (petgraph) of modules with desired relative poses δ_ij on its
//! edges (eqs 17–19 generalised), and generators for large fleets (`Chain`, `Grid`, `Ring`).
//!
//! Each module has a *slot*: its desired pose in the formation frame. δ_ij = slot_i − slot_j,
//! expressed in the formation frame; rotating the formation by θ (rotate-into-wind) rotates every
//! δ_ij by θ ([`Formation::delta_earth`]).

use crate::math::{Vec3, rotate_offset};
use petgraph::graph::{NodeIndex, UnGraph};
use serde::{Deserialize, Serialize};

/// A pose written for people: metres and degrees.
#[derive(Clone, Copy, Debug, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PoseSpec {
    /// North (m).
    pub x_m: f64,
    /// East (m).
    pub y_m: f64,
    /// Heading (degrees).
    #[serde(default)]
    pub yaw_deg: f64,
}

impl PoseSpec {
    /// As η = [x, y, ψ] (m, m, rad).
    pub fn to_eta(&self) -> Vec3 {
        Vec3::new(self.x_m, self.y_m, self.yaw_deg.to_radians())
    }
}

/// One module written out explicitly.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ModuleSpec {
    /// Name, unique in the fleet (used by protocols and conditions).
    pub name: String,
    /// Initial pose.
    pub start: PoseSpec,
    /// DP set point (its slot in the formation, Earth frame at formation heading 0).
    pub setpoint: PoseSpec,
}

/// How the fleet and its neighbour graph are written in a scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub enum FleetSpec {
    /// Explicit modules; `edges` names neighbour pairs (default: a chain in file order).
    Modules {
        /// The modules.
        modules: Vec<ModuleSpec>,
        /// Neighbour pairs by name; empty = chain in file order.
        #[serde(default)]
        edges: Vec<(String, String)>,
    },
    /// `count` modules in a line along the formation x axis, `spacing_m` apart, first at `origin`.
    Chain {
        /// Number of modules.
        count: usize,
        /// Centre spacing (m).
        spacing_m: f64,
        /// Set point of the first module; the formation heading is its yaw.
        origin: PoseSpec,
        /// Offset of every start pose from its set point.
        #[serde(default)]
        start_offset: PoseSpec,
    },
    /// A `rows` × `cols` grid with 4-neighbour edges.
    Grid {
        /// Rows (along formation x).
        rows: usize,
        /// Columns (along formation y).
        cols: usize,
        /// Spacing (m).
        spacing_m: f64,
        /// Set point of module (0, 0).
        origin: PoseSpec,
        /// Offset of every start pose from its set point.
        #[serde(default)]
        start_offset: PoseSpec,
    },
    /// `count` modules on a circle of radius `radius_m`, each linked to its two neighbours.
    Ring {
        /// Number of modules (≥ 3).
        count: usize,
        /// Radius (m).
        radius_m: f64,
        /// Centre of the ring (heading = formation heading).
        centre: PoseSpec,
        /// Offset of every start pose from its set point.
        #[serde(default)]
        start_offset: PoseSpec,
    },
}

/// Most modules in a fleet (checked before anything is allocated).
pub const MAX_FLEET_MODULES: usize = 20_000;

/// Largest |x|, |y| of any start pose or slot (m).
pub const MAX_COORD_M: f64 = 1e6;

impl FleetSpec {
    /// How many modules the spec describes (`None` if the count overflows `u64`), without
    /// building anything.
    pub fn module_count(&self) -> Option<u64> {
        match self {
            FleetSpec::Modules { modules, .. } => Some(modules.len() as u64),
            FleetSpec::Chain { count, .. } | FleetSpec::Ring { count, .. } => Some(*count as u64),
            FleetSpec::Grid { rows, cols, .. } => (*rows as u64).checked_mul(*cols as u64),
        }
    }
}

/// An inconsistent formation.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FormationError {
    /// Empty fleet.
    #[error("the fleet has no modules")]
    Empty,
    /// Duplicate module name.
    #[error("duplicate module name '{0}'")]
    DuplicateName(String),
    /// An edge names an unknown module.
    #[error("edge ({0}, {1}) names an unknown module")]
    UnknownModule(String, String),
    /// A self-loop edge.
    #[error("edge ({0}, {0}) links a module to itself")]
    SelfLoop(String),
    /// More modules than [`MAX_FLEET_MODULES`].
    #[error("the fleet has {0} modules, at most {MAX_FLEET_MODULES}")]
    TooLarge(String),
    /// The same neighbour pair listed twice.
    #[error("edge ({0}, {1}) is listed twice")]
    DuplicateEdge(String, String),
    /// A start pose or slot beyond [`MAX_COORD_M`] or not finite.
    #[error(
        "module '{module}': {which} = ({x}, {y}, {yaw_rad} rad) is out of range (|x|, |y| ≤ {MAX_COORD_M:e} m, finite)"
    )]
    PoseOutOfRange {
        /// Module name.
        module: String,
        /// `start` or `setpoint`.
        which: &'static str,
        /// x (m).
        x: f64,
        /// y (m).
        y: f64,
        /// yaw (rad).
        yaw_rad: f64,
    },
    /// A non-finite or non-positive size.
    #[error("formation {field} = {value} is invalid: {why}")]
    Bad {
        /// Field.
        field: &'static str,
        /// Value.
        value: f64,
        /// Why.
        why: &'static str,
    },
}

/// Edge payload: the desired relative pose δ_ij = slot_i − slot_j in the formation frame, where
/// i is the edge's source node.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Link {
    /// δ_ij (formation frame).
    pub delta: Vec3,
}

/// A built formation: names, start poses, slots, the neighbour graph, and per-module neighbour
/// lists (precomputed, so the control loop never walks the graph).
#[derive(Clone, Debug)]
pub struct Formation {
    /// Module names, by index.
    pub names: Vec<String>,
    /// Start poses η(0).
    pub starts: Vec<Vec3>,
    /// Slots: desired poses at formation heading `heading0` (Earth frame).
    pub slots: Vec<Vec3>,
    /// The formation heading the slots are written at (rad).
    pub heading0: f64,
    /// Neighbour graph; node weight = module index.
    pub graph: UnGraph<usize, Link>,
    /// `neighbours[i]` = `[(j, δ_ij in the formation frame)]`, in a deterministic order.
    pub neighbours: Vec<Vec<(usize, Vec3)>>,
}

impl Formation {
    /// The module named `name`, if the fleet has one (names are fleet-wide and unique).
    pub fn module_of(&self, name: &str) -> Option<crate::types::ModuleId> {
        self.names
            .iter()
            .position(|m| m == name)
            .map(crate::types::ModuleId::new)
    }

    /// Build from a fleet spec.
    pub fn build(spec: &FleetSpec) -> Result<Self, FormationError> {
        match spec.module_count() {
            Some(n) if n <= MAX_FLEET_MODULES as u64 => {}
            Some(n) => return Err(FormationError::TooLarge(n.to_string())),
            None => return Err(FormationError::TooLarge("more than 2^64".into())),
        }
        let p = Placed::of(spec)?;
        if p.names.is_empty() {
            return Err(FormationError::Empty);
        }
        p.check_poses()?;
        Ok(p.into_formation())
    }

    /// Number of modules.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// True for an empty formation (never, once built).
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// Number of edges.
    pub fn edge_count(&self) -> usize {
        self.graph.edge_count()
    }

    /// Index of a module by name.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    /// δ_ij rotated into the Earth frame when the formation is turned by `theta` from its
    /// written heading (rad). The heading component is unchanged.
    #[inline]
    pub fn delta_earth(delta_formation: &Vec3, heading: f64) -> Vec3 {
        rotate_offset(delta_formation, heading)
    }

    /// Centroid of the slots (m, m; heading = written formation heading).
    pub fn slot_centroid(&self) -> Vec3 {
        let n = self.slots.len() as f64;
        let mut c = Vec3::zeros();
        for s in &self.slots {
            c.x += s.x / n;
            c.y += s.y / n;
        }
        c.z = self.heading0;
        c
    }
}

/// The modules of a fleet spec before the neighbour graph: names, start poses, slots, edges
/// (module indices) and the formation heading.
#[derive(Default)]
struct Placed {
    names: Vec<String>,
    starts: Vec<Vec3>,
    slots: Vec<Vec3>,
    edges: Vec<(usize, usize)>,
    heading0: f64,
}

/// `v` must be finite and positive.
fn positive(field: &'static str, v: f64) -> Result<(), FormationError> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err(FormationError::Bad {
            field,
            value: v,
            why: "must be finite and > 0",
        })
    }
}

impl Placed {
    /// Place the modules of `spec`: listed, or generated (chain, grid, ring).
    fn of(spec: &FleetSpec) -> Result<Placed, FormationError> {
        let mut p = Placed::default();
        match spec {
            FleetSpec::Modules {
                modules,
                edges: named,
            } => return Placed::listed(modules, named),
            FleetSpec::Chain {
                count,
                spacing_m,
                origin,
                start_offset,
            } => {
                positive("spacing_m", *spacing_m)?;
                let o = origin.to_eta();
                p.heading0 = o.z;
                for i in 0..*count {
                    let slot = o + rotate_offset(&Vec3::new(i as f64 * spacing_m, 0.0, 0.0), o.z);
                    push_generated(
                        &mut p.names,
                        &mut p.starts,
                        &mut p.slots,
                        i,
                        slot,
                        start_offset,
                    );
                }
                p.edges.extend((1..*count).map(|i| (i - 1, i)));
            }
            FleetSpec::Grid {
                rows,
                cols,
                spacing_m,
                origin,
                start_offset,
            } => {
                positive("spacing_m", *spacing_m)?;
                let o = origin.to_eta();
                p.heading0 = o.z;
                for r in 0..*rows {
                    for c in 0..*cols {
                        let i = r * cols + c;
                        let slot = o + rotate_offset(
                            &Vec3::new(r as f64 * spacing_m, c as f64 * spacing_m, 0.0),
                            o.z,
                        );
                        push_generated(
                            &mut p.names,
                            &mut p.starts,
                            &mut p.slots,
                            i,
                            slot,
                            start_offset,
                        );
                        if c > 0 {
                            p.edges.push((i - 1, i));
                        }
                        if r > 0 {
                            p.edges.push((i - cols, i));
                        }
                    }
                }
            }
            FleetSpec::Ring {
                count,
                radius_m,
                centre,
                start_offset,
            } => {
                positive("radius_m", *radius_m)?;
                if *count < 3 {
                    return Err(FormationError::Bad {
                        field: "count",
                        value: *count as f64,
                        why: "a ring needs ≥ 3 modules",
                    });
                }
                let c = centre.to_eta();
                p.heading0 = c.z;
                for i in 0..*count {
                    let a = std::f64::consts::TAU * i as f64 / *count as f64;
                    let off = Vec3::new(radius_m * a.cos(), radius_m * a.sin(), 0.0);
                    let slot = Vec3::new(c.x, c.y, c.z) + rotate_offset(&off, c.z);
                    push_generated(
                        &mut p.names,
                        &mut p.starts,
                        &mut p.slots,
                        i,
                        slot,
                        start_offset,
                    );
                }
                p.edges.extend((0..*count).map(|i| (i, (i + 1) % count)));
            }
        }
        Ok(p)
    }

    /// The listed modules, with the named edges (a chain in file order without them).
    fn listed(
        modules: &[ModuleSpec],
        named: &[(String, String)],
    ) -> Result<Placed, FormationError> {
        let mut p = Placed::default();
        let mut seen = std::collections::HashSet::with_capacity(modules.len());
        for m in modules {
            if !seen.insert(m.name.as_str()) {
                return Err(FormationError::DuplicateName(m.name.clone()));
            }
            p.names.push(m.name.clone());
            p.starts.push(m.start.to_eta());
            p.slots.push(m.setpoint.to_eta());
        }
        p.heading0 = modules
            .first()
            .map(|m| m.setpoint.yaw_deg.to_radians())
            .unwrap_or(0.0);
        if named.is_empty() {
            p.edges.extend((1..p.names.len()).map(|i| (i - 1, i)));
        } else {
            let mut pairs = std::collections::HashSet::with_capacity(named.len());
            for (a, b) in named {
                let ia = p.names.iter().position(|n| n == a);
                let ib = p.names.iter().position(|n| n == b);
                match (ia, ib) {
                    (Some(x), Some(y)) if x == y => {
                        return Err(FormationError::SelfLoop(a.clone()));
                    }
                    (Some(x), Some(y)) => {
                        if !pairs.insert((x.min(y), x.max(y))) {
                            return Err(FormationError::DuplicateEdge(a.clone(), b.clone()));
                        }
                        p.edges.push((x, y))
                    }
                    _ => return Err(FormationError::UnknownModule(a.clone(), b.clone())),
                }
            }
        }
        Ok(p)
    }

    /// Every start pose and setpoint finite and within [`MAX_COORD_M`].
    fn check_poses(&self) -> Result<(), FormationError> {
        let (names, starts, slots) = (&self.names, &self.starts, &self.slots);
        for (i, name) in names.iter().enumerate() {
            for (which, s) in [("start", starts[i]), ("setpoint", slots[i])] {
                if !(crate::math::all_finite(&s)
                    && s.x.abs() <= MAX_COORD_M
                    && s.y.abs() <= MAX_COORD_M)
                {
                    return Err(FormationError::PoseOutOfRange {
                        module: name.clone(),
                        which,
                        x: s.x,
                        y: s.y,
                        yaw_rad: s.z,
                    });
                }
            }
        }
        Ok(())
    }

    /// The neighbour graph, `δ_ij` in the formation frame.
    fn into_formation(self) -> Formation {
        let Placed {
            names,
            starts,
            slots,
            edges,
            heading0,
        } = self;
        let mut graph = UnGraph::with_capacity(names.len(), edges.len());
        let nodes: Vec<NodeIndex> = (0..names.len()).map(|i| graph.add_node(i)).collect();
        let mut neighbours = vec![Vec::new(); names.len()];
        let rot_back = |d: Vec3| rotate_offset(&d, -heading0);
        for &(a, b) in &edges {
            let delta_ab = rot_back(crate::math::pose_error(&slots[a], &slots[b]));
            graph.add_edge(nodes[a], nodes[b], Link { delta: delta_ab });
            neighbours[a].push((b, delta_ab));
            neighbours[b].push((a, -delta_ab));
        }
        Formation {
            names,
            starts,
            slots,
            heading0,
            graph,
            neighbours,
        }
    }
}

fn push_generated(
    names: &mut Vec<String>,
    starts: &mut Vec<Vec3>,
    slots: &mut Vec<Vec3>,
    i: usize,
    slot: Vec3,
    off: &PoseSpec,
) {
    names.push(format!("m{}", i + 1));
    slots.push(slot);
    starts.push(slot + off.to_eta());
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn chain_has_path_edges_and_consistent_deltas() {
        let f = Formation::build(&FleetSpec::Chain {
            count: 5,
            spacing_m: 2.1,
            origin: PoseSpec {
                x_m: 10.0,
                y_m: 5.0,
                yaw_deg: 90.0,
            },
            start_offset: PoseSpec::default(),
        })
        .unwrap();
        assert_eq!(f.len(), 5);
        assert_eq!(f.edge_count(), 4);
        // in the formation frame the chain runs along +x: δ_{1,0} = [2.1, 0, 0]
        let (j, d) = f.neighbours[1][0];
        assert_eq!(j, 0);
        assert!((d - Vec3::new(2.1, 0.0, 0.0)).norm() < 1e-12, "{d:?}");
        // Earth frame at heading 90°: the chain runs north→east
        let de = Formation::delta_earth(&d, f.heading0);
        assert!((de - (f.slots[1] - f.slots[0])).norm() < 1e-12);
    }

    #[test]
    fn grid_has_four_neighbour_edges() {
        let f = Formation::build(&FleetSpec::Grid {
            rows: 3,
            cols: 4,
            spacing_m: 3.0,
            origin: PoseSpec::default(),
            start_offset: PoseSpec::default(),
        })
        .unwrap();
        assert_eq!(f.len(), 12);
        assert_eq!(f.edge_count(), 3 * 3 + 2 * 4);
    }

    #[test]
    fn bad_fleets_are_refused() {
        let m = |n: &str| ModuleSpec {
            name: n.into(),
            start: PoseSpec::default(),
            setpoint: PoseSpec::default(),
        };
        assert!(matches!(
            Formation::build(&FleetSpec::Modules {
                modules: vec![m("a"), m("a")],
                edges: vec![]
            }),
            Err(FormationError::DuplicateName(_))
        ));
        assert!(matches!(
            Formation::build(&FleetSpec::Modules {
                modules: vec![m("a"), m("b")],
                edges: vec![("a".into(), "c".into())]
            }),
            Err(FormationError::UnknownModule(..))
        ));
        assert!(
            Formation::build(&FleetSpec::Chain {
                count: 3,
                spacing_m: f64::NAN,
                origin: PoseSpec::default(),
                start_offset: PoseSpec::default()
            })
            .is_err()
        );
        assert!(matches!(
            Formation::build(&FleetSpec::Modules {
                modules: vec![],
                edges: vec![]
            }),
            Err(FormationError::Empty)
        ));
    }
}
