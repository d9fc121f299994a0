//! Campaigns (issue 12): the report is identical for any job count and any sharding, and a
//! failed run is recorded with a command that reproduces it alone.

use flotilla::campaign::{self, Plan, Report, Shard, ShardFile};
use flotilla::sim::LoadedScenario;
use std::path::Path;

fn plan(name: &str, duration: f64, seeds: u64, first: Option<u64>, vary: &[&str]) -> Plan {
    plan_from(name, duration, seeds, first, vary, 0.0)
}

fn plan_from(
    name: &str,
    duration: f64,
    seeds: u64,
    first: Option<u64>,
    vary: &[&str],
    errors_from: f64,
) -> Plan {
    let p = format!("{}/examples/scenarios/{name}", env!("CARGO_MANIFEST_DIR"));
    let mut l = LoadedScenario::load(Path::new(&p)).unwrap();
    l.scenario.duration_s = duration.try_into().unwrap();
    let vary = vary
        .iter()
        .map(|v| campaign::parse_vary(v).unwrap())
        .collect();
    // the docking automata's success state; a scenario without protocol has none
    let success: Vec<String> = if l.scenario.protocol.is_some() {
        vec!["Coord".into()]
    } else {
        vec![]
    };
    Plan::new(l, Path::new(&p), seeds, first, vary, errors_from, &success).unwrap()
}

fn json(r: &Report) -> String {
    serde_json::to_string_pretty(r).unwrap()
}

#[test]
fn report_is_identical_for_any_jobs_and_sharding() {
    let p = plan_from(
        "fig4_single_dp.ron",
        15.0,
        3,
        None,
        &["sensors.pos_sigma_m=0.005,0.02"],
        10.0,
    );
    assert_eq!(p.runs(), 6);
    let one = campaign::run_plan(&p, Shard::ALL, 1, &|_| {}).unwrap();
    let two = campaign::run_plan(&p, Shard::ALL, 2, &|_| {}).unwrap();
    let a = json(&Report::from_records(&p, one.clone()).unwrap());
    assert_eq!(a, json(&Report::from_records(&p, two).unwrap()));
    // three shards, merged in reverse order, through their JSON files
    let mut files = vec![];
    for i in (0..3).rev() {
        let shard = Shard { index: i, count: 3 };
        let records = campaign::run_plan(&p, shard, 2, &|_| {}).unwrap();
        let f = ShardFile {
            plan: p.spec.clone(),
            runs: p.runs(),
            shard,
            records,
        };
        files.push(serde_json::from_str(&serde_json::to_string(&f).unwrap()).unwrap());
    }
    let merged = campaign::merge_shards(&p, files).unwrap();
    assert_eq!(a, json(&Report::from_records(&p, merged).unwrap()));
    // the grid varies: the two sigma levels give different error figures
    let r = Report::from_records(&p, one).unwrap();
    assert_eq!(r.points.len(), 2);
    assert_ne!(
        r.points[0].aggregate.peak_pos_error_m.max,
        r.points[1].aggregate.peak_pos_error_m.max
    );
    // a missing shard is refused
    let part = campaign::run_plan(&p, Shard { index: 0, count: 2 }, 1, &|_| {}).unwrap();
    assert!(Report::from_records(&p, part).is_err());
}

#[test]
fn a_failed_run_is_recorded_with_a_command_that_reproduces_it() {
    // fig. 9 cut at 60 s: the docking cannot have finished, so runs end outside a home state
    let p = plan("fig9_docking.ron", 60.0, 2, Some(40), &[]);
    let recs = campaign::run_plan(&p, Shard::ALL, 2, &|_| {}).unwrap();
    let r = Report::from_records(&p, recs.clone()).unwrap();
    assert_eq!(r.failure_count, 2);
    let f = &r.failures[1];
    assert_eq!(f.id.seed, 41);
    assert!(
        f.reproduce
            .ends_with("fig9_docking.ron --seeds 1 --first-seed 41"),
        "{}",
        f.reproduce
    );
    assert!(f.why.contains("home state"), "{}", f.why);
    // the reproducing plan gives the same record
    let alone = plan("fig9_docking.ron", 60.0, 1, Some(41), &[]);
    let again = campaign::run_plan(&alone, Shard::ALL, 1, &|_| {}).unwrap();
    let mut expect = recs[1].clone();
    expect.id.run = 0;
    assert_eq!(again[0], expect);
}

#[test]
fn bad_campaign_arguments_are_refused() {
    assert!(campaign::parse_vary("nonsense.field=1").is_err());
    assert!(campaign::parse_vary("protocol.network.loss=0.1,x").is_err());
    assert!(campaign::parse_vary("protocol.network.loss=NaN").is_err());
    assert!(Shard::parse("2/2").is_err());
    assert!(Shard::parse("0/0").is_err());
    // a grid value the scenario refuses is caught before anything runs
    let p = format!(
        "{}/examples/scenarios/fig9_docking.ron",
        env!("CARGO_MANIFEST_DIR")
    );
    let l = LoadedScenario::load(Path::new(&p)).unwrap();
    let vary = vec![campaign::parse_vary("protocol.network.loss=0.1,1.5").unwrap()];
    let e = Plan::new(l, Path::new(&p), 2, None, vary, 0.0, &["Coord".into()]).unwrap_err();
    assert!(e.to_string().contains("loss"), "{e}");
}

/// Every number in a JSON value (to check a file holds no stand-in for NaN/inf).
fn numbers(v: &serde_json::Value, out: &mut Vec<f64>) {
    match v {
        serde_json::Value::Number(n) => out.push(n.as_f64().unwrap()),
        serde_json::Value::Array(a) => a.iter().for_each(|x| numbers(x, out)),
        serde_json::Value::Object(o) => o.values().for_each(|x| numbers(x, out)),
        _ => {}
    }
}

#[test]
fn the_cli_writes_the_same_campaign_json_for_any_jobs_and_shards() {
    let exe = env!("CARGO_BIN_EXE_flotilla");
    let scenario = format!(
        "{}/examples/scenarios/fig4_single_dp.ron",
        env!("CARGO_MANIFEST_DIR")
    );
    let base = std::env::temp_dir().join(format!("flotilla_campaign_cli_{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&base);
    let run = |out: &Path, extra: &[&str]| {
        let o = std::process::Command::new(exe)
            .args(["campaign", &scenario, "--seeds", "3", "--errors-from", "10"])
            .args([
                "--vary",
                "duration_s=15",
                "--vary",
                "sensors.pos_sigma_m=0.005,0.02",
            ])
            .arg("--out")
            .arg(out)
            .args(extra)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        String::from_utf8(o.stdout).unwrap()
    };
    let (one, two, sh) = (base.join("one"), base.join("two"), base.join("shards"));
    run(&one, &["--jobs", "1"]);
    let said = run(&two, &["--jobs", "2"]);
    // no protocol in fig. 4: no docking figures in the summary line
    assert!(said.contains("no protocol"), "{said}");
    run(&sh, &["--jobs", "2", "--shard", "1/2"]);
    run(&sh, &["--jobs", "1", "--shard", "0/2"]);
    let o = std::process::Command::new(exe)
        .args(["campaign", "merge"])
        .arg(sh.join("shard-1-of-2.json"))
        .arg(sh.join("shard-0-of-2.json"))
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let read = |d: &Path, f: &str| std::fs::read(d.join(f)).unwrap();
    for f in ["campaign.json", "runs.csv"] {
        assert_eq!(read(&one, f), read(&two, f), "{f}: --jobs 1 vs 2");
        assert_eq!(read(&one, f), read(&sh, f), "{f}: whole vs merged shards");
    }
    // JSON holds only finite numbers (non-finite figures are absent or null)
    let v: serde_json::Value = serde_json::from_slice(&read(&one, "campaign.json")).unwrap();
    let mut all = vec![];
    numbers(&v, &mut all);
    assert!(!all.is_empty() && all.iter().all(|x| x.is_finite()));
    assert_eq!(v["runs"], 6);
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn a_module_that_lost_power_is_left_out_of_home_and_docked() {
    // m3 stops mid-approach at 250 s (seed 9); m2 is told at 253 s and releases the berth
    let p = plan("power_loss_docking.ron", 270.0, 1, Some(9), &[]);
    let r = &campaign::run_plan(&p, Shard::ALL, 1, &|_| {}).unwrap()[0];
    assert_eq!(r.powered_off, ["m3"], "{r:?}");
    // frozen where it stopped: not a home state, but it no longer counts
    assert!(
        r.protocol_states.contains(&"m3:Approach".to_string()),
        "{r:?}"
    );
    assert!(r.ended_home && r.success && !r.failed(), "{r:?}");
    // the dead hull drifts; its rows after the loss are not control errors
    assert!(r.peak_pos_error_m.unwrap() < 0.1, "{r:?}");
    let csv = campaign::runs_csv(&p, std::slice::from_ref(r));
    assert!(
        csv.lines().next().unwrap().contains(",powered_off,"),
        "{csv}"
    );
}

#[test]
fn a_lossy_fig9_campaign_reports_assemble_against_its_contract() {
    // issue 23: the fig9 docking at 30 % loss, a few seeds; every completed `assemble` stint is
    // measured against the shipped contract (automata/manoeuvres/assemble.ron)
    let p = plan(
        "fig9_docking.ron",
        420.0,
        3,
        Some(1),
        &["protocol.network.loss=0.3"],
    );
    let recs = campaign::run_plan(&p, Shard::ALL, 2, &|_| {}).unwrap();
    let r = Report::from_records(&p, recs.clone()).unwrap();
    let c = r
        .contracts
        .iter()
        .find(|c| c.manoeuvre == "assemble")
        .expect("assemble declares a contract");
    let stints: Vec<_> = recs
        .iter()
        .flat_map(|r| r.manoeuvres.iter())
        .filter(|m| m.manoeuvre == "assemble")
        .collect();
    assert!(!stints.is_empty(), "no assemble stint in three lossy runs");
    assert!(c.completed.n >= 1, "{c:?}");
    assert_eq!(
        c.completed.n,
        stints.iter().filter(|m| m.completed).count(),
        "every completed stint is in the report"
    );
    let (lo, hi) = (c.completed.min.unwrap(), c.completed.max.unwrap());
    assert!(lo <= hi && lo > 0.0, "{c:?}");
    // the report's margins are the durations against the declared bounds
    assert!((c.margin_below_s.unwrap() - (lo - c.min_s)).abs() < 1e-9);
    assert!((c.margin_above_s.unwrap() - (c.max_s - hi)).abs() < 1e-9);
    assert_eq!(c.supported, c.left_contract == 0 && c.completed.n > 0);
}
