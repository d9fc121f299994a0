//! The second shipped protocol (issue 24): automata/spread, a two-phase commit with a veto in
//! which the followers back away from their leader. It validates, checks for 2 and 3
//! followers on lossy, duplicating links of capacity 2 with the duplicate filter, runs in
//! closed loop so that the vessels do what it commands, and has a campaign with a success
//! rate.

#[path = "common/shipped.rs"]
mod shipped;

use flotilla::campaign::{self, Plan, Report, Shard};
use flotilla::verify::{CheckOptions, Verdict, run_check};
use std::path::Path;

#[test]
fn spread_validates_clean() {
    let names = flotilla::protocol::loader::ManoeuvreNames::builtin();
    let facts = flotilla::verify::commands::Facts::load(None, None).unwrap();
    let (n, r) = flotilla::verify::validate::validate_paths_with_table(
        &["automata/spread".into()],
        &names,
        &facts,
    );
    assert_eq!(n, 3);
    assert!(r.errors.is_empty(), "{:?}", r.errors);
    assert!(
        r.warnings.is_empty(),
        "{:?}",
        r.warnings.iter().map(|w| w.to_string()).collect::<Vec<_>>()
    );
}

fn check(followers: usize, symmetry: bool) -> flotilla::verify::CheckReport {
    run_check(
        &CheckOptions {
            paths: vec!["automata/spread".into()],
            replicate: vec![("follower".into(), followers)],
            capacity: 2,
            lossy: true,
            duplicating: true,
            duplicate_filter: true,
            symmetry,
            threads: 2,
            ..CheckOptions::default()
        },
        &mut |_| {},
    )
    .unwrap()
}

#[test]
fn spread_holds_for_two_and_three_followers_on_lossy_duplicating_links() {
    for (k, symmetry) in [(2, false), (3, true)] {
        let r = check(k, symmetry);
        for p in &r.properties {
            assert_eq!(p.verdict, Verdict::Holds, "K = {k}: {} fails:\n{r}", p.name);
        }
        // the declared ones, and the built-ins (deadlock freedom, recoverability, the table)
        assert_eq!(r.properties.len(), 8, "{r}");
        assert!(r.states > 1000, "K = {k}: {} states", r.states);
    }
}

#[test]
fn the_followers_back_away_to_their_stand_off() {
    let out = shipped::run(shipped::scenario("spread"));
    let s = &out.summary;
    let state = |id: &str| {
        s.modules
            .iter()
            .find(|m| m.id == id)
            .and_then(|m| m.protocol_state.clone())
            .unwrap()
    };
    assert_eq!(state("lead"), "Committed");
    assert_eq!(state("f1"), "Clear");
    assert_eq!(state("f2"), "Clear");
    for m in &s.modules {
        assert!(m.refusals.is_empty(), "{}: {:?}", m.id, m.refusals);
    }
    // where they ended: 3 m apart at the start, past the 5.5 m of separate's termination now,
    // f1 to the west of the leader and f2 to the east
    let last = |id: &str| {
        let k = out.log.modules.iter().position(|m| m == id).unwrap() as u32;
        out.log
            .rows
            .iter()
            .rev()
            .find(|r| r.module == k)
            .unwrap()
            .eta
    };
    let (f1, lead, f2) = (last("f1"), last("lead"), last("f2"));
    assert!(lead.x - f1.x > 5.5, "f1 at {f1:?}, lead at {lead:?}");
    assert!(f2.x - lead.x > 5.5, "f2 at {f2:?}, lead at {lead:?}");
    assert!((lead.x - 10.0).abs() < 0.3, "the leader held: {lead:?}");
    // the manoeuvres the vessels ran: separate, then DP where they stopped
    let switches: Vec<String> = out
        .switches
        .iter()
        .filter(|w| w.module == "f1")
        .map(|w| w.switch.to.clone())
        .collect();
    assert!(
        switches.windows(2).any(|w| w == ["separate", "dp"]),
        "{switches:?}"
    );
}

#[test]
fn a_veto_aborts_and_nobody_moves() {
    let out = shipped::run(shipped::scenario("spread_veto"));
    let s = &out.summary;
    let states: Vec<(String, String)> = s
        .modules
        .iter()
        .map(|m| (m.id.clone(), m.protocol_state.clone().unwrap()))
        .collect();
    assert!(
        states.contains(&("lead".into(), "Aborted".into())),
        "{states:?}"
    );
    assert!(
        states.contains(&("f1".into(), "Released".into())),
        "{states:?}"
    );
    assert!(
        states.contains(&("f2".into(), "Released".into())),
        "{states:?}"
    );
    assert!(out.switches.iter().all(|w| w.switch.to != "separate"));
}

#[test]
fn a_lossy_campaign_has_a_success_rate() {
    let p = Path::new(env!("CARGO_MANIFEST_DIR")).join("examples/scenarios/spread_lossy.ron");
    let l = flotilla::sim::LoadedScenario::load(&p).unwrap();
    let plan = Plan::new(
        l,
        &p,
        4,
        Some(1),
        vec![],
        0.0,
        &["Clear".into(), "Committed".into()],
    )
    .unwrap();
    let recs = campaign::run_plan(&plan, Shard::ALL, 2, &|_| {}).unwrap();
    let r = Report::from_records(&plan, recs).unwrap();
    assert_eq!(r.all.runs, 4);
    // every run ends home; the success states are reached in most (a lost Commit costs 2 s)
    assert_eq!(r.all.success_rate, 1.0, "{:?}", r.failures);
    assert!(r.all.success_state_fraction >= 0.75, "{:?}", r.all);
    assert!(r.all.time_to_success_s.p50.unwrap() > 16.0, "{:?}", r.all);
    // the spread never runs `assemble`: its contract is not reported (it says nothing of it)
    assert!(r.contracts.is_empty(), "{:?}", r.contracts);
    // an unknown success state is refused before anything runs
    let l = flotilla::sim::LoadedScenario::load(&p).unwrap();
    let e = Plan::new(l, &p, 1, None, vec![], 0.0, &["Cleared".into()]).unwrap_err();
    assert!(e.to_string().contains("Cleared"), "{e}");
}
