//! Building the timed network: clocks, timer durations, the manoeuvre table and the
//! bounded-response monitors.

use super::*;

impl<'a> ProtocolTimed<'a> {
    /// Build the timed network of `m` with `goals` (the within monitors referenced by
    /// [`GoalDef::Within`]).
    pub fn new(
        m: &'a Model,
        opt: &TimedOptions,
        library: Option<&ManoeuvreLibrary>,
        goals: Vec<GoalDef>,
        withins: Vec<WithinGoal>,
    ) -> Result<Self, VerifyError> {
        let res = opt.resolution_s;
        if !(res.is_finite() && res > 0.0) {
            return Err(Limit::Timed(format!("resolution {res} s must be > 0")).into());
        }
        let dmin = units("latency", opt.latency_s, res)?;
        let dmax = dmin + units("jitter", opt.jitter_s, res)?;
        let mut next = 1u16;
        let mut alloc = || {
            let c = next;
            next += 1;
            c
        };
        let mut timer_clock = vec![];
        let mut timer_dur = vec![];
        for i in 0..m.n_inst {
            let a = m.sys.automaton(i);
            let mut cl = vec![];
            let mut du = vec![];
            for (name, d) in &a.timers {
                cl.push(alloc());
                du.push(units(&format!("timer {name} of {}", a.name), *d, res)?);
            }
            timer_clock.push(cl);
            timer_dur.push(du);
        }
        let mut slot_clock = vec![];
        for _ in 0..m.chans.len() {
            let mut s = [0u16; MAX_CAP];
            for x in s.iter_mut().take(m.net.capacity) {
                *x = alloc();
            }
            slot_clock.push(s);
        }
        let mut mans = vec![];
        if let Some(lib) = library {
            for c in lib.specs() {
                let contract = match &c.spec.contract {
                    None => None,
                    Some(k) => Some((
                        units(&format!("{}.contract.min_s", c.spec.name), k.min_s, res)?,
                        units(&format!("{}.contract.max_s", c.spec.name), k.max_s, res)?,
                    )),
                };
                let early = c.spec.contract.as_ref().map(|k| k.early.clone());
                let has = |o: EarlyOutcome| early.as_ref().is_none_or(|e| e.contains(&o));
                mans.push(ManInfo {
                    name: c.spec.name.clone(),
                    contract,
                    completes: c.termination.is_some(),
                    refused: has(EarlyOutcome::Refused),
                    violated: has(EarlyOutcome::InvariantViolated),
                    next: c.next,
                });
            }
        }
        if mans.len() > 250 {
            return Err(Limit::Timed("more than 250 manoeuvre specs".into()).into());
        }
        let man_clock = (0..m.n_inst).map(|_| alloc()).collect();
        let mut within_goal = vec![0u16; withins.len()];
        for (g, d) in goals.iter().enumerate() {
            if let GoalDef::Within(k) = d {
                within_goal[*k] = g as u16;
            }
        }
        let obs_clock = withins.iter().map(|_| alloc()).collect();
        let n_clocks = next as usize - 1;
        if n_clocks > 62 {
            return Err(Limit::Timed(format!(
                "{n_clocks} clocks needed (timers, channel slots, manoeuvres, monitors); at most 62"
            ))
            .into());
        }
        let man_local = (0..m.n_inst)
            .map(|i| {
                let a = m.sys.automaton(i);
                mans.iter().map(|x| a.manoeuvre_id(&x.name)).collect()
            })
            .collect();
        let local_man = (0..m.n_inst)
            .map(|i| {
                let a = m.sys.automaton(i);
                a.manoeuvres
                    .iter()
                    .map(|n| mans.iter().position(|x| &x.name == n))
                    .collect()
            })
            .collect();
        Ok(ProtocolTimed {
            m,
            res,
            dmin,
            dmax,
            timer_clock,
            timer_dur,
            slot_clock,
            man_clock,
            obs_clock,
            n_clocks,
            mans,
            man_local,
            local_man,
            goals,
            withins,
            within_goal,
            nominal_only: opt.nominal_only,
        })
    }
}
