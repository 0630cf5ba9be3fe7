//! `host-trainer experiment` (issue 12, items 3, 4 and their tests in item 6): the plan skips
//! finished runs and resumes killed ones, the runner spawns exactly the plan's children (a fake
//! `train` executable records its command lines), `--collect` rebuilds the tables from run
//! folders, and the Slurm script has one array task per run, passes `bash -n` and runs the
//! runner's command lines. One real grid of a single tiny run checks the whole chain.

mod support;
use host_trainer::grid::{self, GridSpec, Outcome, RunState};
use host_trainer::metrics::{self, EpisodeRow, Summary, COLUMNS};
use host_trainer::results;
use std::os::unix::fs::PermissionsExt;
use std::path::{Path, PathBuf};
use std::process::Command;

const EXE: &str = env!("CARGO_BIN_EXE_host-trainer");

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("ht-grid-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A run folder as `train` leaves it: `metrics.csv` (episodes at 100, 200, … steps, evaluation ER
/// and CTV growing linearly to `er` and `ctv`), `summary.json`, and a checkpoint when killed.
fn fake_run(dir: &Path, algo: &str, seed: u64, er: f64, ctv: f64, episodes: usize, of: usize) {
    std::fs::create_dir_all(dir).unwrap();
    let rows: Vec<EpisodeRow> = (1..=episodes)
        .map(|e| EpisodeRow {
            episode: e,
            env_steps: 100 * e,
            eval_er: er * e as f64 / episodes as f64,
            eval_ecv: (seed % 2) as f64,
            ctv: ctv * e as f64 / episodes as f64,
            wall_time_s: 2.0 * e as f64,
            ..Default::default()
        })
        .collect();
    let s = Summary::from_rows("cartpole-move", algo, seed, &rows, episodes == of);
    metrics::write_files(dir, &rows, &s).unwrap();
    if episodes < of {
        std::fs::write(dir.join("checkpoint.bin"), b"not a real checkpoint").unwrap();
    }
}

/// A stand-in for `host-trainer`: appends its arguments to `LOG`, fails (exit 3) for mbpo seed
/// 2, otherwise leaves a finished run folder in `--out`.
fn fake_exe(dir: &Path) -> (PathBuf, PathBuf) {
    let log = dir.join("invocations.log");
    let csv = dir.join("template-metrics.csv");
    std::fs::write(
        &csv,
        format!(
            "{}\n1,100,0,0,3,0,1.5,0,0,0,0,0,0,0,0,0,0,1.000\n",
            COLUMNS.join(",")
        ),
    )
    .unwrap();
    let script = format!(
        r#"#!/bin/sh
echo "$*" >> '{log}'
out=; algo=; seed=
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out=$2; shift ;;
    --algo) algo=$2; shift ;;
    --seed) seed=$2; shift ;;
  esac
  shift
done
if [ "$algo" = mbpo ] && [ "$seed" = 2 ]; then
  echo "fake train: mbpo seed 2 breaks" >&2
  exit 3
fi
mkdir -p "$out"
cp '{csv}' "$out/metrics.csv"
cat > "$out/summary.json" <<EOF
{{"task": "cartpole-move", "algo": "$algo", "seed": $seed, "episodes": 1, "env_steps": 100,
 "final_eval_er": 1.5, "final_eval_ecv": 0.0, "best_eval_er": 1.5, "ctv": 3.0,
 "interventions": 0, "wall_time_s": 1.0, "steps_per_s": 100.0, "finished": true}}
EOF
"#,
        log = log.display(),
        csv = csv.display()
    );
    let exe = dir.join("fake-host-trainer");
    std::fs::write(&exe, script).unwrap();
    std::fs::set_permissions(&exe, std::fs::Permissions::from_mode(0o755)).unwrap();
    (exe, log)
}

fn invocations(log: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_to_string(log)
        .unwrap_or_default()
        .lines()
        .map(str::to_string)
        .collect();
    v.sort();
    v
}

fn grid(out: &Path) -> GridSpec {
    GridSpec {
        task: "cartpole-move".into(),
        algos: vec!["drpo".into(), "mbpo".into()],
        seeds: 3,
        preset: "quick".into(),
        set: vec!["episodes=2".into()],
        out: out.to_path_buf(),
    }
}

fn host_trainer(args: &[&str]) -> (bool, String, String) {
    let o = Command::new(EXE).args(args).output().unwrap();
    (
        o.status.success(),
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn a_resumed_experiment_skips_finished_runs_resumes_killed_ones_and_reports_failures() {
    let root = tmp("runner");
    let out = root.join("results");
    let g = grid(&out);
    fake_run(&out.join("drpo-s0"), "drpo", 0, 10.0, 4.0, 2, 2); // finished
    fake_run(&out.join("drpo-s1"), "drpo", 1, 10.0, 4.0, 1, 2); // killed after 1 of 2
    let plan = grid::plan(&g).unwrap();
    assert_eq!(plan.len(), 6);
    assert!(matches!(&plan[0].state, RunState::Finished(s) if s.finished && s.seed == 0));
    assert_eq!(plan[1].state, RunState::Resume);
    assert!(plan[2..].iter().all(|p| p.state == RunState::Fresh));
    let actions: Vec<Option<bool>> = plan.iter().map(|p| p.action()).collect();
    assert_eq!(
        actions,
        [
            None,
            Some(true),
            Some(false),
            Some(false),
            Some(false),
            Some(false)
        ]
    );

    let (exe, log) = fake_exe(&root);
    let mut lines = Vec::new();
    let res = grid::run_grid(&g, &plan, &exe, 2, &mut |r| {
        lines.push(grid::progress_line(lines.len() + 1, 6, r))
    });
    // No child for the finished run; --resume for the killed one only; the runner's command lines.
    let mut expected: Vec<String> = plan
        .iter()
        .filter_map(|p| Some(g.train_args(&p.run, p.action()?).join(" ")))
        .collect();
    expected.sort();
    assert_eq!(invocations(&log), expected);
    assert_eq!(expected.len(), 5);
    assert!(!expected.iter().any(|l| l.contains("drpo-s0")));
    assert!(expected
        .iter()
        .any(|l| l.contains("drpo-s1") && l.ends_with("--resume")));
    assert_eq!(
        expected.iter().filter(|l| l.contains("--resume")).count(),
        1
    );

    assert_eq!(res.len(), 6);
    assert!(matches!(&res[0].outcome, Outcome::Skipped(_)));
    assert!(matches!(
        &res[1].outcome,
        Outcome::Done { resumed: true, .. }
    ));
    let Outcome::Failed(why) = &res[5].outcome else {
        panic!("mbpo seed 2 should fail: {:?}", res[5]);
    };
    assert!(
        why.contains("exit status: 3") && why.contains("mbpo seed 2 breaks"),
        "{why}"
    );
    assert_eq!(lines.len(), 6);
    assert!(
        lines[0].starts_with("[1/6] drpo seed 0: already finished, skipped (ER 10.00"),
        "{lines:?}"
    );
    assert!(
        lines.iter().any(|l| l.contains("mbpo seed 2: FAILED")),
        "{lines:?}"
    );
    assert!(lines
        .iter()
        .any(|l| l.contains("drpo seed 1: resumed, ER 1.50, ECV 0.00, CTV 3, wall 1 s")));

    // Run again: only the failed run is left.
    let again = grid::plan(&g).unwrap();
    let todo: Vec<String> = again
        .iter()
        .filter(|p| p.action().is_some())
        .map(|p| grid::run_dir_name(&p.run.algo, p.run.seed))
        .collect();
    assert_eq!(todo, ["mbpo-s2"]);

    // A folder of another run is an error, not a skip.
    fake_run(&out.join("mbpo-s1"), "drpo", 1, 1.0, 1.0, 2, 2);
    let e = format!("{:#}", grid::plan(&g).unwrap_err());
    assert!(
        e.contains("holds drpo on cartpole-move seed 1, not mbpo"),
        "{e}"
    );
}

#[test]
fn collect_reproduces_the_tables_from_run_folders() {
    let root = tmp("collect");
    let runs = root.join("cartpole-move");
    // drpo: final ER 10, 12, 14 → mean 12, s = 2, s/√3 = 1.154701, t(0.975; 2) = 4.302653
    // → ± 4.968275. CTV 3, 6, 9 → 6 ± 7.452. mbpo: one seed → "–".
    for (seed, er, ctv) in [(0, 10.0, 3.0), (1, 12.0, 6.0), (2, 14.0, 9.0)] {
        fake_run(
            &runs.join(format!("drpo-s{seed}")),
            "drpo",
            seed,
            er,
            ctv,
            4,
            4,
        );
    }
    fake_run(&runs.join("mbpo-s0"), "mbpo", 0, 20.0, 50.0, 4, 4);
    std::fs::create_dir_all(runs.join("not-a-run")).unwrap();

    let (ok, stdout, stderr) = host_trainer(&["experiment", "--collect", runs.to_str().unwrap()]);
    assert!(ok, "{stdout}{stderr}");
    let md = std::fs::read_to_string(runs.join("results.md")).unwrap();
    let csv = std::fs::read_to_string(runs.join("results.csv")).unwrap();
    assert!(
        md.contains("| drpo | 3 | 3 | 400 | 12.00 ± 4.97 | 0.33 ± 1.43 | 12.00 ± 4.97 | 6.0 ± 7.5 | 8.0 ± 0.0 |"),
        "{md}"
    );
    assert!(
        md.contains(
            "| mbpo | 1 | 1 | 400 | 20.00 ± – | 0.00 ± – | 20.00 ± – | 50.0 ± – | 8.0 ± – |"
        ),
        "{md}"
    );
    assert!(
        md.contains("| drpo | 2 | 4 | 400 | 14.00 | 0.00 | 14.00 | 9 | 8.0 | – | – | drpo-s2 |"),
        "{md}"
    );
    let drpo = csv.lines().nth(1).unwrap();
    let f: Vec<&str> = drpo.split(',').collect();
    assert_eq!(
        &f[..7],
        ["cartpole-move", "drpo", "3", "3", "400", "400", "12"]
    );
    assert!(
        (f[7].parse::<f64>().unwrap() - 4.968275).abs() < 1e-5,
        "{drpo}"
    );
    assert!(
        csv.contains("\ncartpole-move,mbpo,1,1,400,400,20,,0,,50,,8,,8,20,,,,,,,,\n"),
        "{csv}"
    );
    assert!(std::fs::metadata(runs.join("curves.png")).unwrap().len() > 10_000);
    // the claims: CTV 6 against mbpo's 50; ECV 0.33 (seed 1 violates); ER 12 against 20 (bar 18)
    assert!(
        md.contains("- Is DRPO's CTV the lowest? yes: DRPO 6.0 ± 7.5 against the lowest baseline, mbpo 50.0 ± –"),
        "{md}"
    );
    assert!(
        md.contains("- Is DRPO's final ECV 0? **no**: final ECV 0.33 ± 1.43."),
        "{md}"
    );
    assert!(
        md.contains("within 10 % of the best baseline's? **no**: final ER: DRPO 12.00 ± 4.97 against the best baseline, mbpo 20.00 ± – (60 % of it; the bar is 18.00)"),
        "{md}"
    );

    // The library gives the same text, and the runner's tables equal the collected ones: a grid
    // over the same (finished) folders spawns nothing and writes the same results.md.
    let lib = results::collect(&runs, &[]).unwrap();
    assert_eq!(results::to_markdown(&lib), md);
    assert_eq!(results::to_csv(&lib), csv);
    std::fs::remove_file(runs.join("results.md")).unwrap();
    let (ok, stdout, stderr) = host_trainer(&[
        "experiment",
        "--task",
        "cartpole-move",
        "--algos",
        "drpo,mbpo",
        "--seeds",
        "1",
        "--preset",
        "quick",
        "--out",
        runs.to_str().unwrap(),
    ]);
    assert!(ok, "{stdout}{stderr}");
    assert!(stdout.contains("2 runs (2 finished, 0 to run"), "{stdout}");
    let md1 = std::fs::read_to_string(runs.join("results.md")).unwrap();
    assert!(md1.contains("| drpo | 1 | 1 | 400 | 10.00 ± – |"), "{md1}");
    // Copied elsewhere (as from a cluster), the folders collect to the same tables.
    let copy = root.join("copied");
    std::fs::create_dir_all(&copy).unwrap();
    for d in ["drpo-s0", "drpo-s1", "drpo-s2", "mbpo-s0"] {
        std::fs::create_dir_all(copy.join(d)).unwrap();
        for f in ["summary.json", "metrics.csv"] {
            std::fs::copy(runs.join(d).join(f), copy.join(d).join(f)).unwrap();
        }
    }
    let (ok, _, stderr) = host_trainer(&["experiment", "--collect", copy.to_str().unwrap()]);
    assert!(ok, "{stderr}");
    assert_eq!(
        std::fs::read_to_string(copy.join("results.csv")).unwrap(),
        csv
    );
    let (ok, _, stderr) = host_trainer(&[
        "experiment",
        "--collect",
        root.join("none").to_str().unwrap(),
    ]);
    assert!(!ok && stderr.contains("reading"), "{stderr}");
}

/// A folder of grids (one per value of a swept setting) collects to one row per value.
#[test]
fn collect_of_a_sweep_gives_one_row_per_subgrid() {
    let root = tmp("sweep");
    let sweep = root.join("car-goal-phi-sweep");
    for (sub, er) in [("phi-1", 2.0), ("phi2", 6.0)] {
        for seed in 0..2 {
            let d = sweep
                .join(sub)
                .join(format!("drpo-uncertainty-only-s{seed}"));
            fake_run(
                &d,
                "drpo-uncertainty-only",
                seed,
                er + seed as f64,
                1.0,
                3,
                3,
            );
        }
    }
    let (ok, stdout, stderr) = host_trainer(&["experiment", "--collect", sweep.to_str().unwrap()]);
    assert!(ok, "{stdout}{stderr}");
    let md = std::fs::read_to_string(sweep.join("results.md")).unwrap();
    assert!(
        md.contains("| drpo-uncertainty-only [phi-1] | 2 | 2 | 300 | 2.50 ± 6.35 |"),
        "{md}"
    );
    assert!(
        md.contains("| drpo-uncertainty-only [phi2] | 2 | 2 | 300 | 6.50 ± 6.35 |"),
        "{md}"
    );
    assert!(!md.contains("paper's claims"), "no drpo, no claims: {md}");
}

#[test]
fn slurm_script_has_one_array_task_per_run_passes_bash_n_and_runs_the_same_command_lines() {
    let root = tmp("slurm");
    let out = root.join("results");
    let (ok, stdout, stderr) = host_trainer(&[
        "experiment",
        "--emit",
        "slurm",
        "--task",
        "cartpole-move",
        "--algos",
        "drpo,mbpo",
        "--seeds",
        "3",
        "--preset",
        "quick",
        "--set",
        "episodes=2",
        "--out",
        out.to_str().unwrap(),
        "--sbatch=--time=02:00:00",
    ]);
    assert!(ok, "{stdout}{stderr}");
    assert!(stdout.contains("6 array tasks"), "{stdout}");
    let path = out.join("experiment.sbatch");
    let script = std::fs::read_to_string(&path).unwrap();
    assert!(script.starts_with("#!/bin/bash\n"));
    assert!(script.contains("\n#SBATCH --array=0-5\n"), "{script}");
    assert!(script.contains("\n#SBATCH --time=02:00:00\n"));
    let g = grid(&out);
    let runs = g.runs();
    for (i, r) in runs.iter().enumerate() {
        let arm = format!(
            "  {i}) algo={} seed={} out={} ;;\n",
            r.algo,
            r.seed,
            r.dir.display()
        );
        assert!(script.contains(&arm), "{arm}{script}");
    }
    assert_eq!(script.matches(" ;;\n").count(), runs.len() + 1, "{script}");
    let n = Command::new("bash").arg("-n").arg(&path).output().unwrap();
    assert!(n.status.success(), "{}", String::from_utf8_lossy(&n.stderr));

    // Run three array tasks with the fake trainer: a finished run is skipped, a killed one
    // resumes, a fresh one starts, each with the runner's command line.
    fake_run(&out.join("drpo-s0"), "drpo", 0, 1.0, 1.0, 2, 2);
    fake_run(&out.join("drpo-s1"), "drpo", 1, 1.0, 1.0, 1, 2);
    let (exe, log) = fake_exe(&root);
    for task in 0..3 {
        let o = Command::new("bash")
            .arg(&path)
            .env("SLURM_ARRAY_TASK_ID", task.to_string())
            .env("HOST_TRAINER", &exe)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        if task == 0 {
            assert!(String::from_utf8_lossy(&o.stdout).contains("already finished, skipped"));
        }
    }
    let mut expected = vec![
        g.train_args(&runs[1], true).join(" "),
        g.train_args(&runs[2], false).join(" "),
    ];
    expected.sort();
    assert_eq!(invocations(&log), expected);
    let o = Command::new("bash")
        .arg(&path)
        .env("SLURM_ARRAY_TASK_ID", "6")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
}

#[test]
fn a_tiny_real_grid_trains_writes_the_tables_and_is_skipped_when_run_again() {
    let out = tmp("real").join("cartpole-move");
    let mut args: Vec<String> = [
        "experiment",
        "--task",
        "cartpole-move",
        "--algos",
        "mbpo",
        "--seeds",
        "1",
        "--preset",
        "quick",
        "--jobs",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    // `support::tiny()`: every stage of the loop inside three short episodes.
    for kv in support::TINY {
        args.push("--set".into());
        args.push(kv.into());
    }
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let (ok, stdout, stderr) = host_trainer(&argv);
    assert!(ok, "{stdout}{stderr}");
    assert!(stdout.contains("[1/1] mbpo seed 0: ER "), "{stdout}");
    let s = grid::read_summary(&out.join("mbpo-s0")).unwrap();
    assert!(s.finished && s.episodes == 3);
    let md = std::fs::read_to_string(out.join("results.md")).unwrap();
    assert!(md.contains("| mbpo | 1 | 1 | 180 |"), "{md}");
    assert!(out.join("curves.png").is_file() && out.join("mbpo-s0/train.log").is_file());
    let (ok, stdout, stderr) = host_trainer(&argv);
    assert!(ok, "{stdout}{stderr}");
    assert!(
        stdout.contains("[1/1] mbpo seed 0: already finished, skipped"),
        "{stdout}"
    );
    // A different config over the finished folder warns instead of silently mixing.
    let mut other = argv.clone();
    other.push("--set");
    other.push("hidden=32");
    let (ok, _, stderr) = host_trainer(&other);
    assert!(ok && stderr.contains("hidden: 16 → 32"), "{stderr}");
}
