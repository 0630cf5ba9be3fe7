//! Properties every task shares: ids, specs, determinism, snapshots, clipping, CSV exchange.

use tasks::csv::{parse_state, read_actions, write_trajectory};
use tasks::{make, rollout, spec, ActionSequence, EpisodeMode, RandomPolicy, TaskId, ZeroPolicy};

/// `--state` parsing and `set_state` number state values alike: 0-based, the index into
/// `state_names`.
#[test]
fn state_values_are_numbered_from_0_everywhere() {
    for id in TaskId::ALL {
        let names = spec(id).state_names;
        let mut task = make(id, EpisodeMode::Eval);
        for (i, name) in names.iter().enumerate() {
            let mut text: Vec<String> = vec!["0".into(); names.len()];
            text[i] = "oops".into();
            assert_eq!(
                parse_state(&text.join(",")).unwrap_err(),
                format!("state value {i} ('oops') is not a number")
            );
            let mut state = vec![0.0; names.len()];
            state[i] = f64::NAN;
            assert_eq!(
                task.set_state(&state).unwrap_err().to_string(),
                format!("{id}: state value {i} ({name}) is not finite")
            );
        }
    }
}

#[test]
fn ids_round_trip_and_unknown_lists_known() {
    for id in TaskId::ALL {
        assert_eq!(id.to_string().parse::<TaskId>().unwrap(), id);
    }
    let names: Vec<String> = TaskId::ALL.iter().map(|t| t.to_string()).collect();
    assert_eq!(
        names,
        [
            "cartpole-move",
            "quadrotor",
            "point-goal",
            "car-goal",
            "point-goal1",
            "car-goal1"
        ]
    );
    let e = "pointgoal".parse::<TaskId>().unwrap_err().to_string();
    assert_eq!(
        e,
        "unknown task 'pointgoal'; known tasks: cartpole-move, quadrotor, point-goal, car-goal, point-goal1, car-goal1"
    );
}

#[test]
fn specs_are_consistent() {
    let table: Vec<(usize, usize, usize, usize, bool)> = TaskId::ALL
        .iter()
        .map(|&id| {
            let s = spec(id);
            assert_eq!(s.id, id);
            assert_eq!(s.obs_names.len(), s.obs_dim);
            assert_eq!((s.act_low.len(), s.act_high.len()), (s.act_dim, s.act_dim));
            assert_eq!(make(id, EpisodeMode::Train).spec(), &s);
            (
                s.obs_dim,
                s.act_dim,
                s.max_steps,
                s.n_constraints,
                s.constraint_known,
            )
        })
        .collect();
    assert_eq!(
        table,
        [
            (4, 1, 1000, 4, true),
            (12, 2, 360, 2, true),
            (27, 2, 1000, 1, false),
            (27, 2, 1000, 1, false),
            (27, 2, 1000, 1, false),
            (27, 2, 1000, 1, false),
        ]
    );
    assert_eq!(spec(TaskId::CartpoleMove).dt, 0.04);
    assert_eq!(spec(TaskId::Quadrotor).dt, 1.0 / 60.0);
    assert_eq!(spec(TaskId::PointGoal).dt, 0.02);
    assert_eq!(spec(TaskId::CarGoal).dt, 0.04);
}

#[test]
fn same_seed_same_trajectory_bit_for_bit() {
    for id in TaskId::ALL {
        for mode in [EpisodeMode::Train, EpisodeMode::Eval] {
            let run = || {
                let mut task = make(id, mode);
                let s = task.spec().clone();
                let mut policy = RandomPolicy::new(&s.act_low, &s.act_high, 99);
                rollout(task.as_mut(), 42, None, &mut policy).unwrap()
            };
            let (a, b) = (run(), run());
            assert!(!a.is_empty());
            assert_eq!(a, b, "{id} {mode:?}");
        }
    }
}

#[test]
fn snapshot_and_clone_continue_identically() {
    for id in TaskId::ALL {
        let mut task = make(id, EpisodeMode::Eval);
        let s = task.spec().clone();
        let mut policy = RandomPolicy::new(&s.act_low, &s.act_high, 5);
        task.reset(8);
        let mut actions = Vec::new();
        for t in 0..30 {
            let a = tasks::Policy::act(&mut policy, &[], t).unwrap();
            task.step(&a);
            actions.push(a);
        }
        let mut copy = task.boxed_clone();
        let snapshot = task.state();
        let later: Vec<_> = actions.iter().map(|a| task.step(a)).collect();
        let again: Vec<_> = actions.iter().map(|a| copy.step(a)).collect();
        assert_eq!(later, again, "{id}: boxed_clone");
        // set_state(state()) restores the physics; the episode clock stays where the restored task is.
        let mut restored = copy.boxed_clone();
        let _ = restored.set_state(&snapshot).unwrap();
        assert_eq!(restored.state(), snapshot, "{id}: set_state");
    }
}

#[test]
fn nan_and_out_of_range_actions_are_sanitised() {
    for id in TaskId::ALL {
        let mut a = make(id, EpisodeMode::Eval);
        let mut b = make(id, EpisodeMode::Eval);
        let n = a.spec().act_dim;
        let wild: Vec<f32> = (0..n)
            .map(|i| if i == 0 { f32::NAN } else { 9.0 })
            .collect();
        let tame: Vec<f32> = (0..n).map(|i| if i == 0 { 0.0 } else { 1.0 }).collect();
        assert_eq!(a.step(&wild), b.step(&tame), "{id}");
        assert!(a.state().iter().all(|v| v.is_finite()));
    }
}

#[test]
fn zero_policy_runs_each_task_to_an_end() {
    for id in TaskId::ALL {
        let mut task = make(id, EpisodeMode::Eval);
        let n = task.spec().act_dim;
        let t = rollout(task.as_mut(), 1, None, &mut ZeroPolicy { act_dim: n }).unwrap();
        let last = t.len() - 1;
        assert!(t.terminated[last] || t.truncated[last], "{id}");
        assert_eq!(t.states.len(), t.len() + 1);
        assert_eq!(t.observations.len(), t.len() + 1);
    }
}

#[test]
fn csv_row_state_reproduces_the_next_row() {
    // The state of row t and the action of row t + 1, fed back through reset_to, give row t + 1.
    for id in TaskId::ALL {
        let mut task = make(id, EpisodeMode::Eval);
        let s = task.spec().clone();
        let mut policy = RandomPolicy::new(&s.act_low, &s.act_high, 3);
        let traj = rollout(task.as_mut(), 4, None, &mut policy).unwrap();
        let t = 3.min(traj.len() - 1);
        let mut again = make(id, EpisodeMode::Eval);
        // Navigation layouts come from the seed, so reset with the same one.
        again.reset_to(4, &traj.states[t]).unwrap();
        if id == TaskId::Quadrotor {
            // The quadrotor's episode clock restarts at the nearest waypoint; compare physics only.
            again.step(&traj.actions[t]);
            assert_eq!(again.state(), traj.states[t + 1], "{id}");
        } else if !id.is_navigation() {
            assert_eq!(
                again.step(&traj.actions[t]).obs,
                traj.observations[t + 1],
                "{id}"
            );
        } else {
            // The accelerometer needs the previous substep, so compare the physical state.
            again.step(&traj.actions[t]);
            assert_eq!(again.state(), traj.states[t + 1], "{id}");
        }
    }
}

#[test]
fn csv_has_header_and_one_row_per_step() {
    let mut task = make(TaskId::CartpoleMove, EpisodeMode::Eval);
    let traj = rollout(
        task.as_mut(),
        0,
        None,
        &mut ActionSequence(vec![vec![0.5]; 3]),
    )
    .unwrap();
    let mut out = Vec::new();
    write_trajectory(task.spec(), &traj, &mut out).unwrap();
    let text = String::from_utf8(out).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 5);
    assert_eq!(
        lines[0],
        "step,s_x,s_theta,s_x_dot,s_theta_dot,o_x,o_theta,o_x_dot,o_theta_dot,a0,reward,cost,h0,h1,h2,h3,terminated,truncated"
    );
    assert_eq!(lines[1], "0,0,0,0,0,0,0,0,0,,,,,,,,,");
    let row: Vec<&str> = lines[3].split(',').collect();
    assert_eq!(row.len(), 18);
    assert_eq!(row[0], "2");
    // Printed f64 parse back to the same bits.
    assert_eq!(row[1].parse::<f64>().unwrap(), traj.states[2][0]);
    assert_eq!(row[9], "0.5");
}

#[test]
fn actions_csv_reader_names_bad_lines() {
    let ok = read_actions("a0,a1\n# comment\n0.5, -1\n\n1,2\n", 2).unwrap();
    assert_eq!(ok, vec![vec![0.5, -1.0], vec![1.0, 2.0]]);
    let e = read_actions("0.5,1\n0.2\n", 2).unwrap_err();
    assert_eq!(
        e.to_string(),
        "line 2: expected 2 comma-separated values, found 1"
    );
    let e = read_actions("0.5\nabc\n", 1).unwrap_err();
    assert_eq!(e.to_string(), "line 2: 'abc' is not a finite number");
    let e = read_actions("0.5\nNaN\n", 1).unwrap_err();
    assert_eq!(e.line, 2);
    assert_eq!(parse_state("1, 0,2.5").unwrap(), vec![1.0, 0.0, 2.5]);
    assert_eq!(
        parse_state("1,x").unwrap_err(),
        "state value 1 ('x') is not a number"
    );
}
