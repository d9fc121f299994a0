//! Checks of a loaded scenario, by part, in the order a reader meets them in the file: every
//! limit of [`limits`] and every name; an error names the field (its line and column are added
//! by [`LoadedScenario::from_str`]).

use super::{EventAction, LoadedScenario, ManoeuvreSource, ScenarioError, limits, safe_name};

impl LoadedScenario {
    /// Every check, in order; the first failing one is the error.
    pub(super) fn validate(&self) -> Result<(), ScenarioError> {
        let s = &self.scenario;
        safe_name(&s.name).map_err(|e| self.bad_field("name", format!("= {:?}: {e}", s.name)))?;
        let steps = self.validate_time()?;
        let modules = self.validate_fleet(steps)?;
        self.validate_log(steps, modules)?;
        self.validate_protocol()?;
        self.validate_controller()?;
        self.validate_metrics()?;
        self.validate_events()?;
        self.validate_names()?;
        s.environment
            .validate()
            .map_err(|e| self.invalid(e.to_string()))?;
        Ok(())
    }

    /// The step and the duration; returns the number of steps.
    fn validate_time(&self) -> Result<u64, ScenarioError> {
        use limits::*;
        let s = &self.scenario;
        let (dt_s, duration_s) = (s.dt_s.get(), s.duration_s.get());
        if !(MIN_DT_S..=MAX_DT_S).contains(&dt_s) {
            return Err(self.bad_field(
                "dt_s",
                format!("= {:?} must be in [{MIN_DT_S}, {MAX_DT_S}] s", s.dt_s),
            ));
        }
        if !(duration_s >= dt_s && duration_s <= MAX_DURATION_S) {
            return Err(self.bad_field(
                "duration_s",
                format!(
                    "= {:?} must be in [dt_s = {:?}, {MAX_DURATION_S:e}] s (at least one step)",
                    s.duration_s, s.dt_s
                ),
            ));
        }
        let steps = self.steps();
        if steps > MAX_STEPS {
            return Err(self.bad_field(
                "duration_s",
                format!(
                    "/ dt_s = {steps} steps, at most {MAX_STEPS} (duration_s = {:?}, dt_s = {:?})",
                    s.duration_s, s.dt_s
                ),
            ));
        }
        Ok(steps)
    }

    /// The fleet's size and module names, and the run's module-steps; returns the module count.
    fn validate_fleet(&self, steps: u64) -> Result<u64, ScenarioError> {
        use limits::*;
        let s = &self.scenario;
        let modules = s.fleet.module_count().unwrap_or(u64::MAX);
        if modules > MAX_FLEET_MODULES as u64 {
            return Err(self.bad_field(
                "fleet",
                format!(
                    "has {} modules, at most {MAX_FLEET_MODULES}",
                    if modules == u64::MAX {
                        "more than 2^64".to_string()
                    } else {
                        modules.to_string()
                    }
                ),
            ));
        }
        // module names become file names (pose_<name>.svg, forces_<name>.svg): one safe
        // path component each, checked here like the scenario name (issue 24: a `../` name
        // wrote outside the output folder)
        if let crate::formation::FleetSpec::Modules { modules, .. } = &s.fleet {
            for (k, m) in modules.iter().enumerate() {
                safe_name(&m.name).map_err(|e| {
                    self.bad_field(
                        &format!("fleet.modules[{k}].name"),
                        format!("= {:?}: {e}", m.name),
                    )
                })?;
            }
        }
        if s.protocol.is_some() && modules > MAX_PROTOCOL_MODULES as u64 {
            return Err(self.bad_field(
                "fleet",
                format!(
                    "has {modules} modules, at most {MAX_PROTOCOL_MODULES} with a protocol section"
                ),
            ));
        }
        if steps.saturating_mul(modules) > MAX_MODULE_STEPS {
            return Err(self.bad_field(
                "duration_s",
                format!(
                    "/ dt_s × modules = {steps} × {modules} module-steps, at most {MAX_MODULE_STEPS:e}"
                ),
            ));
        }
        Ok(modules)
    }

    /// The log's size.
    fn validate_log(&self, steps: u64, modules: u64) -> Result<(), ScenarioError> {
        use limits::*;
        let s = &self.scenario;
        if s.log.every_n_steps == 0 {
            return Err(self.bad_field("log.every_n_steps", "must be ≥ 1".into()));
        }
        let rows = (steps / s.log.every_n_steps as u64 + 1)
            .saturating_mul(modules.min(s.log.max_modules as u64));
        if rows > MAX_LOG_ROWS {
            return Err(self.bad_field(
                "log.every_n_steps",
                format!(
                    "= {:?} with log.max_modules = {:?} gives {rows} log rows, at most {MAX_LOG_ROWS}: log less often or fewer modules",
                    s.log.every_n_steps, s.log.max_modules
                ),
            ));
        }
        Ok(())
    }

    /// The blend time and the protocol section.
    fn validate_protocol(&self) -> Result<(), ScenarioError> {
        let s = &self.scenario;
        if let Some(b) = s.blend_s
            && !(b >= 0.0)
        {
            return Err(self.bad_field("blend_s", format!("= {b:?} must be ≥ 0")));
        }
        if let Some(p) = &s.protocol {
            if !(p.state_period_s >= s.dt_s) {
                return Err(self.bad_field(
                    "protocol.state_period_s",
                    format!(
                        "= {:?} must be ≥ dt_s = {:?} (one broadcast per step at most)",
                        p.state_period_s, s.dt_s
                    ),
                ));
            }
            if p.lost_after_s.get() > 1e6 {
                return Err(self.bad_field(
                    "protocol.lost_after_s",
                    format!("= {:?} must be in [0, 1e6] s", p.lost_after_s),
                ));
            }
            p.network
                .default
                .validate("protocol.network.default")
                .map_err(|e| self.invalid(e.to_string()))?;
            for o in &p.network.links {
                o.link
                    .validate(&format!("protocol.network.links {} -> {}", o.from, o.to))
                    .map_err(|e| self.invalid(e.to_string()))?;
            }
            for (name, c) in &p.conditions {
                c.validate(&format!("protocol.conditions[{name}]"))
                    .map_err(|e| self.invalid(e))?;
            }
        }
        Ok(())
    }

    /// The controller's force limits and filter time constants (at least the step).
    fn validate_controller(&self) -> Result<(), ScenarioError> {
        let s = &self.scenario;
        for (i, l) in s.controller.force_limit.iter().enumerate() {
            if !(*l > 0.0) {
                return Err(self.bad_field(
                    "controller.force_limit",
                    format!("[{i}] = {l:?} must be > 0"),
                ));
            }
        }
        // filter time constants below the step would make ż = (ν_d − z)/T explode
        let filters: &[(&str, [f64; 3])] = match &s.controller.law {
            crate::control::DscLaw::Robust(g) | crate::control::DscLaw::Adaptive(g, _) => {
                &[("t_filter_s", g.t_filter_s)]
            }
            crate::control::DscLaw::NonlinearDamping(g) => &[("tau2_s", g.tau2_s)],
            // the PID baseline has no DSC filter
            crate::control::DscLaw::Pid(_) => &[],
        };
        for (name, v) in filters {
            for (i, x) in v.iter().enumerate() {
                if !(*x >= s.dt_s.get()) {
                    return Err(self.bad_field(
                        &format!("controller.law.{name}"),
                        format!("[{i}] = {x:?} s must be ≥ dt_s = {:?} s", s.dt_s),
                    ));
                }
            }
        }
        Ok(())
    }

    /// The metrics section.
    fn validate_metrics(&self) -> Result<(), ScenarioError> {
        let s = &self.scenario;
        let m = &s.metrics;
        if !(m.settle_pos_m > 0.0) {
            return Err(self.bad_field(
                "metrics.settle_pos_m",
                format!("= {:?} must be > 0", m.settle_pos_m),
            ));
        }
        if !(m.settle_yaw_deg > 0.0) {
            return Err(self.bad_field(
                "metrics.settle_yaw_deg",
                format!("= {:?} must be > 0", m.settle_yaw_deg),
            ));
        }
        if !(m.relative_from_s >= 0.0) {
            return Err(self.bad_field(
                "metrics.relative_from_s",
                format!("= {:?} must be ≥ 0", m.relative_from_s),
            ));
        }
        for (name, v) in [
            ("metrics.stats_from_s", m.stats_from_s),
            ("metrics.stats_hold_s", m.stats_hold_s),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(self.bad_field(name, format!("= {v:?} must be finite and ≥ 0")));
            }
        }
        Ok(())
    }

    /// The events: count, times, random-failure windows, offsets.
    fn validate_events(&self) -> Result<(), ScenarioError> {
        use limits::*;
        let s = &self.scenario;
        if s.events.len() > MAX_EVENTS {
            return Err(self.bad_field(
                "events",
                format!("has {} events, at most {MAX_EVENTS}", s.events.len()),
            ));
        }
        for (k, e) in s.events.iter().enumerate() {
            if !(e.at_s >= 0.0) {
                return Err(self.bad_field(
                    &format!("events[{k}].at_s"),
                    format!("= {:?} must be ≥ 0", e.at_s),
                ));
            }
            if let EventAction::FailRandomThruster { from_s, to_s } = &e.action
                && !(*from_s >= 0.0 && to_s >= from_s)
            {
                return Err(self.bad_field(
                    &format!("events[{k}].to_s"),
                    format!("= {to_s:?} must be ≥ from_s = {from_s:?} ≥ 0"),
                ));
            }
            if let EventAction::Command(c) = &e.action
                && let Some(o) = c.offset
                && o[..2].iter().any(|x| x.abs() > MAX_COORD_M)
            {
                return Err(self.bad_field(
                    &format!("events[{k}].offset"),
                    format!("= {o:?}: |x|, |y| must be at most {MAX_COORD_M:e} m"),
                ));
            }
        }
        Ok(())
    }

    /// Names that must refer to something, checked here so the error names the field (and,
    /// from [`Self::from_str`], its line and column; issue 24): an event's module and a
    /// protocol instance's module must be modules of an explicit fleet, and a commanded
    /// manoeuvre one of the shipped specs when the scenario uses them.
    fn validate_names(&self) -> Result<(), ScenarioError> {
        let s = &self.scenario;
        let crate::formation::FleetSpec::Modules { modules, .. } = &s.fleet else {
            return Ok(());
        };
        let names: Vec<&str> = modules.iter().map(|m| m.name.as_str()).collect();
        let unknown = |n: &str| {
            format!(
                "= {n:?} is not a module of the fleet (modules: {})",
                names.join(", ")
            )
        };
        for (k, e) in s.events.iter().enumerate() {
            if let Some(m) = &e.module
                && !names.contains(&m.as_str())
            {
                return Err(self.bad_field(&format!("events[{k}].module"), unknown(m)));
            }
            if let EventAction::Command(c) = &e.action {
                if let Some(t) = &c.target
                    && !names.contains(&t.as_str())
                {
                    return Err(self.bad_field(&format!("events[{k}].target"), unknown(t)));
                }
                if matches!(s.manoeuvres, ManoeuvreSource::Builtin) {
                    let known = crate::protocol::validate::default_manoeuvres();
                    if !known.contains(&c.manoeuvre.as_str()) {
                        return Err(self.bad_field(
                            &format!("events[{k}].manoeuvre"),
                            format!(
                                "= {:?} is not a manoeuvre spec (known: {})",
                                c.manoeuvre,
                                known.join(", ")
                            ),
                        ));
                    }
                }
            }
        }
        if let Some(p) = &s.protocol {
            for (k, i) in p.instances.iter().enumerate() {
                if !names.contains(&i.module.as_str()) {
                    return Err(self.bad_field(
                        &format!("protocol.instances[{k}].module"),
                        unknown(&i.module),
                    ));
                }
                for (slot, peer) in &i.peers {
                    if !names.contains(&peer.as_str()) {
                        return Err(self.bad_field(
                            &format!("protocol.instances[{k}].peers"),
                            format!("[{slot:?}] {}", unknown(peer)),
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}
