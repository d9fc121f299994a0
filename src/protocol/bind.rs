//! Binding automata to the modules of a fleet: which module runs which automaton, peer slots,
//! offsets, global message ids ([`System`]).

use super::ir::*;
use crate::types::ModuleId;

// ---------------------------------------------------------------------------------------------
// Systems: several automata bound to the modules of a fleet.

/// One protocol instance in a scenario file: which module runs which automaton, and its peers.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InstanceSpec {
    /// Module name (scenario order gives module indices).
    pub module: String,
    /// Automaton name (its `name:` field).
    pub automaton: String,
    /// Peer slot → module name.
    #[serde(default)]
    pub peers: std::collections::BTreeMap<String, String>,
    /// Offset parameter → (dx m, dy m, dpsi rad).
    #[serde(default)]
    pub offsets: std::collections::BTreeMap<String, [f64; 3]>,
}

/// Binding failed (names the offending item).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum BindError {
    /// Unknown module name.
    #[error("instance names unknown module `{0}`")]
    UnknownModule(String),
    /// Unknown automaton name.
    #[error("module `{module}`: unknown automaton `{automaton}`")]
    UnknownAutomaton {
        /// Module.
        module: String,
        /// Automaton.
        automaton: String,
    },
    /// Two instances on one module.
    #[error("module `{0}` runs two protocol instances")]
    DuplicateModule(String),
    /// Peer slot problem.
    #[error("module `{module}`: peer slot `{slot}`: {why}")]
    Peer {
        /// Module.
        module: String,
        /// Slot.
        slot: String,
        /// What is wrong.
        why: String,
    },
    /// Offset parameter problem.
    #[error("module `{module}`: offset `{param}`: {why}")]
    Offset {
        /// Module.
        module: String,
        /// Parameter.
        param: String,
        /// What is wrong.
        why: String,
    },
    /// Too many modules or messages.
    #[error("{0}")]
    Limit(String),
}

/// A message on the wire: global message id (see [`System::messages`]) and payload.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct WireMessage {
    /// Global message id.
    pub msg: u16,
    /// Payload (0 if none).
    pub payload: i8,
}

/// An instance bound into a system.
#[derive(Clone, Debug, PartialEq)]
pub struct Bound {
    /// Module it runs on.
    pub module: ModuleId,
    /// Index into [`System::automata`].
    pub automaton: usize,
    /// Its binding.
    pub binding: Binding,
    /// Offset values per `offset_params` entry (m, m, rad).
    pub offsets: Vec<[f64; 3]>,
    /// Local message id → global id.
    pub to_global: Vec<u16>,
    /// Global message id → local id.
    pub from_global: Vec<Option<MsgId>>,
}

/// Automata bound to a fleet: the unit both the engine and the model checker run.
#[derive(Clone, Debug, PartialEq)]
pub struct System {
    /// The compiled automata.
    pub automata: Vec<Compiled>,
    /// Module names, by index.
    pub modules: Vec<String>,
    /// Instances, in the order given (the engine's deterministic order).
    pub instances: Vec<Bound>,
    /// Global message names.
    pub messages: Vec<String>,
}

impl System {
    /// Bind `instances` (scenario order) onto `modules` (names by index).
    pub fn bind(
        automata: Vec<Compiled>,
        modules: &[String],
        instances: &[InstanceSpec],
    ) -> Result<System, BindError> {
        if modules.len() > MAX_SYSTEM_MODULES {
            return Err(BindError::Limit(format!(
                "{} modules, at most {MAX_SYSTEM_MODULES}",
                modules.len()
            )));
        }
        let mut messages: Vec<String> = vec![];
        for a in &automata {
            for (m, _) in &a.messages {
                if !messages.contains(m) {
                    messages.push(m.clone());
                }
            }
        }
        let runs = runs_on(&automata, modules, instances)?;
        let mut out = vec![];
        for i in instances {
            out.push(bind_instance(&automata, modules, &runs, &messages, i)?);
        }
        Ok(System {
            automata,
            modules: modules.to_vec(),
            instances: out,
            messages,
        })
    }

    /// The compiled automaton of instance `i`.
    pub fn automaton(&self, i: usize) -> &Compiled {
        &self.automata[self.instances[i].automaton]
    }

    /// Initial instance states, in instance order.
    pub fn initial(&self) -> Vec<Instance> {
        (0..self.instances.len())
            .map(|i| self.automaton(i).initial_instance())
            .collect()
    }

    /// Instance running on module `m`.
    pub fn instance_of_module(&self, m: ModuleId) -> Option<usize> {
        self.instances.iter().position(|b| b.module == m)
    }

    /// The event a wire message from `from` is for instance `i` (`None`: the automaton does not
    /// know this message; it is ignored).
    pub fn receive_event(&self, i: usize, from: u8, w: WireMessage) -> Option<Event> {
        let local = (*self.instances[i].from_global.get(w.msg as usize)?)?;
        Some(Event::Receive {
            msg: local,
            from,
            payload: w.payload,
        })
    }

    /// Offer `ev` to instance `i` in state `inst` (= [`Compiled::fire`] with its binding).
    pub fn fire(&self, i: usize, inst: &Instance, ev: &Event) -> Step {
        self.automaton(i).fire(&self.instances[i].binding, inst, ev)
    }

    /// The messages a step's outputs send, as (to module, wire message), broadcasts expanded in
    /// ascending module order.
    pub fn sends<'a>(
        &'a self,
        i: usize,
        outputs: &'a ActionOutputs,
    ) -> impl Iterator<Item = (u8, WireMessage)> + 'a {
        let b = &self.instances[i];
        // no allocation: a send is one recipient, a broadcast the role's recipients
        outputs.as_slice().iter().flat_map(move |o| {
            let (msg, payload, single, role) = match *o {
                Output::Send { msg, to, payload } => (msg, payload, Some(to), None),
                Output::Broadcast { msg, role, payload } => (msg, payload, None, Some(role)),
                _ => (MsgId(0), 0, None, None),
            };
            let w = (single.is_some() || role.is_some()).then(|| WireMessage {
                msg: b.to_global[msg.index()],
                payload,
            });
            let one = single.zip(w);
            let many = role
                .zip(w)
                .into_iter()
                .flat_map(move |(r, w)| b.binding.recipients(r).map(move |m| (m, w)));
            one.into_iter().chain(many)
        })
    }
}

/// The index of module `n`.
fn module_index(modules: &[String], n: &str) -> Result<usize, BindError> {
    modules
        .iter()
        .position(|m| m == n)
        .ok_or_else(|| BindError::UnknownModule(n.to_string()))
}

/// Which automaton runs on which module.
fn runs_on(
    automata: &[Compiled],
    modules: &[String],
    instances: &[InstanceSpec],
) -> Result<Vec<Option<usize>>, BindError> {
    let mut runs: Vec<Option<usize>> = vec![None; modules.len()];
    for i in instances {
        let m = module_index(modules, &i.module)?;
        let a = automata
            .iter()
            .position(|a| a.name == i.automaton)
            .ok_or_else(|| BindError::UnknownAutomaton {
                module: i.module.clone(),
                automaton: i.automaton.clone(),
            })?;
        if runs[m].replace(a).is_some() {
            return Err(BindError::DuplicateModule(i.module.clone()));
        }
    }
    Ok(runs)
}

/// Bind one instance: its module, the roles every module plays for it, its peers, offsets
/// and message ids.
fn bind_instance(
    automata: &[Compiled],
    modules: &[String],
    runs: &[Option<usize>],
    messages: &[String],
    i: &InstanceSpec,
) -> Result<Bound, BindError> {
    let m = module_index(modules, &i.module)?;
    // `runs_on` set the automaton of every instance's module.
    debug_assert!(runs[m].is_some(), "module `{}` runs no automaton", i.module);
    let ai = runs[m].unwrap_or(0);
    let a = &automata[ai];
    let mut role_of = [NO_ROLE; MAX_SYSTEM_MODULES];
    for (k, r) in runs.iter().enumerate() {
        if let Some(r) = r {
            role_of[k] = a.role_id(&automata[*r].roles[0]).unwrap_or(NO_ROLE);
        }
    }
    let peers = bind_peers(a, modules, i, m, &role_of)?;
    let offsets = bind_offsets(a, i)?;
    // `messages` holds every message of every automaton.
    let to_global: Vec<u16> = a
        .messages
        .iter()
        .map(|(n, _)| {
            let g = messages.iter().position(|x| x == n);
            debug_assert!(
                g.is_some(),
                "message `{n}` missing from the system's messages"
            );
            g.unwrap_or(0) as u16
        })
        .collect();
    let from_global = messages.iter().map(|n| a.message_id(n)).collect();
    Ok(Bound {
        module: ModuleId::new(m),
        automaton: ai,
        binding: Binding {
            module: m as u8,
            peers,
            role_of,
            n_modules: modules.len() as u8,
        },
        offsets,
        to_global,
        from_global,
    })
}

/// The modules bound to the peer slots of instance `i` (on module `m`) of automaton `a`.
fn bind_peers(
    a: &Compiled,
    modules: &[String],
    i: &InstanceSpec,
    m: usize,
    role_of: &[RoleId; MAX_SYSTEM_MODULES],
) -> Result<[u8; MAX_PEERS], BindError> {
    // an unknown slot first: a typo (`staton`) is the unknown key, not the slot it
    // leaves unbound
    for slot in i.peers.keys() {
        if !a.peers.iter().any(|p| &p.0 == slot) {
            let declared: Vec<&str> = a.peers.iter().map(|p| p.0.as_str()).collect();
            return Err(BindError::Peer {
                module: i.module.clone(),
                slot: slot.clone(),
                why: format!(
                    "automaton `{}` declares no such peer (its peer slots: {})",
                    a.name,
                    if declared.is_empty() {
                        "none".to_string()
                    } else {
                        declared.join(", ")
                    }
                ),
            });
        }
    }
    let mut peers = [0u8; MAX_PEERS];
    for (k, (slot, role)) in a.peers.iter().enumerate() {
        let perr = |why: String| BindError::Peer {
            module: i.module.clone(),
            slot: slot.clone(),
            why,
        };
        let target = i
            .peers
            .get(slot)
            .ok_or_else(|| perr("not bound (add it under `peers`)".into()))?;
        let pm = module_index(modules, target)?;
        if pm == m {
            return Err(perr("bound to the module itself".into()));
        }
        if role_of[pm] != *role {
            return Err(perr(format!(
                "module `{target}` does not play role `{}`",
                a.roles[role.index()]
            )));
        }
        peers[k] = pm as u8;
    }
    Ok(peers)
}

/// The offset parameters of instance `i` of automaton `a`, in declaration order.
fn bind_offsets(a: &Compiled, i: &InstanceSpec) -> Result<Vec<[f64; 3]>, BindError> {
    let mut offsets = vec![];
    for p in &a.offset_params {
        let v = i.offsets.get(p).ok_or_else(|| BindError::Offset {
            module: i.module.clone(),
            param: p.clone(),
            why: "not supplied".into(),
        })?;
        if !v.iter().all(|x| x.is_finite()) {
            return Err(BindError::Offset {
                module: i.module.clone(),
                param: p.clone(),
                why: format!("{v:?} is not finite"),
            });
        }
        offsets.push(*v);
    }
    Ok(offsets)
}
