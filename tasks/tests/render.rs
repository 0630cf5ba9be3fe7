//! Pictures: every task draws several labelled episodes into one PNG; bad input is refused.
#![cfg(feature = "render")]

use tasks::{make, render_episodes, rollout, EpisodeMode, RandomPolicy, TaskId, ZeroPolicy};

#[test]
fn draws_overlaid_episodes_for_every_task() {
    let dir = std::env::temp_dir().join(format!("tasks-render-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    for id in TaskId::ALL {
        let mut task = make(id, EpisodeMode::Eval);
        let s = task.spec().clone();
        let zero = rollout(
            task.as_mut(),
            2,
            None,
            &mut ZeroPolicy { act_dim: s.act_dim },
        )
        .unwrap();
        let mut random = RandomPolicy::new(&s.act_low, &s.act_high, 1);
        let rand = rollout(task.as_mut(), 2, None, &mut random).unwrap();
        let path = dir.join(format!("{id}.png"));
        render_episodes(
            id,
            &[("without shield", &zero), ("with shield", &rand)],
            &path,
        )
        .unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{id}");
        assert!(bytes.len() > 10_000, "{id}: {} bytes", bytes.len());
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn refuses_empty_and_mixed_input() {
    let path = std::env::temp_dir().join("tasks-render-never-written.png");
    let e = render_episodes(TaskId::Quadrotor, &[], &path).unwrap_err();
    assert!(e.to_string().ends_with("no episode to draw"), "{e}");
    let mut cp = make(TaskId::CartpoleMove, EpisodeMode::Eval);
    let t = rollout(cp.as_mut(), 0, None, &mut ZeroPolicy { act_dim: 1 }).unwrap();
    let e = render_episodes(TaskId::Quadrotor, &[("a", &t)], &path).unwrap_err();
    assert!(
        e.to_string()
            .ends_with("episode 'a' is of task cartpole-move, not quadrotor"),
        "{e}"
    );
    assert!(!path.exists());
}
