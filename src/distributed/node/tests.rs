//! A node builds one stack (issue 26); its initial exchange is its neighbours' broadcast.

use super::setup::set_up;
use crate::onboard::stacks_built;
use crate::sim::LoadedScenario;
use crate::sim::assemble::{assemble, build_stack, build_world, resolve};

fn load(file: &str) -> LoadedScenario {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples/scenarios")
        .join(file);
    LoadedScenario::load(&path).unwrap()
}

/// Issue 26: a node builds its own stack and no other; the world side builds none. The
/// counter is per thread, so tests running in parallel do not disturb it; the simulator's
/// `assemble` building every stack shows that it counts.
#[test]
fn a_node_builds_one_stack_and_the_world_none() {
    // with a protocol (Fig 9) and without (Fig 5: the initial exchange is direct)
    for file in ["fig9_docking.ron", "fig5_coordinated_dp.ron"] {
        let loaded = load(file);
        let r = resolve(&loaded).unwrap();
        let n = r.len();
        assert!(n >= 3, "{file}: {n} modules");
        let before = stacks_built();
        let hulls = build_world(&r).unwrap();
        assert_eq!(hulls.len(), n);
        assert_eq!(stacks_built() - before, 0, "{file}: the world built stacks");
        for (i, name) in r.formation.names.iter().enumerate() {
            let before = stacks_built();
            let setup = set_up(&loaded, name).unwrap();
            assert_eq!(stacks_built() - before, 1, "{file}: node {name}");
            assert_eq!(setup.me, i);
            assert_eq!(setup.stack.module(), crate::types::ModuleId::new(i));
        }
        let before = stacks_built();
        let a = assemble(&loaded).unwrap();
        assert_eq!(a.stacks.len(), n);
        assert_eq!(stacks_built() - before, n as u64, "{file}: assemble");
    }
}

/// The node's initial exchange (no protocol) takes the neighbours' states from their
/// configuration, not their stacks: it must be what their stacks would broadcast.
#[test]
fn the_initial_exchange_is_what_the_neighbours_stacks_broadcast() {
    let loaded = load("fig5_coordinated_dp.ron");
    let r = resolve(&loaded).unwrap();
    assert!(r.protocol.is_none());
    for (j, m) in r.modules.iter().enumerate() {
        let stack = build_stack(&r, crate::types::ModuleId::new(j)).unwrap();
        assert_eq!(stack.broadcast(0.0), m.initial_broadcast(), "module {j}");
    }
    let setup = set_up(&loaded, &r.formation.names[0]).unwrap();
    assert_eq!(setup.initial.len(), r.formation.neighbours[0].len());
    assert!(!setup.initial.is_empty());
}
