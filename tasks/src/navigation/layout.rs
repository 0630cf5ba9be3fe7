//! Placement of robot, goal and hazards by rejection sampling (Safety-Gym's rule): each object is drawn
//! uniformly in the arena shrunk by its keep-out and accepted if its distance to every object placed
//! before is at least the sum of the two keep-outs. Order: robot, goal, hazards.

use rand::Rng;

/// Tries per object before the whole layout is redrawn.
const TRIES_PER_OBJECT: usize = 1000;
/// Whole-layout redraws before giving up (unreachable with the shipped configurations).
const LAYOUT_TRIES: usize = 1000;

/// Keep-out radii and arena of one level.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    /// Half side of the square arena (m).
    pub arena: f64,
    /// Robot keep-out (m).
    pub robot_keepout: f64,
    /// Goal keep-out (m).
    pub goal_keepout: f64,
    /// Hazard keep-out (m).
    pub hazard_keepout: f64,
    /// Number of hazards.
    pub n_hazards: usize,
}

/// Robot, goal and hazard centres of one episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Placed {
    /// Robot start.
    pub robot: [f64; 2],
    /// First goal.
    pub goal: [f64; 2],
    /// Hazard centres.
    pub hazards: Vec<[f64; 2]>,
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (a[0] - b[0], a[1] - b[1]);
    (dx * dx + dy * dy).sqrt()
}

/// Draw one object with keep-out `k` clear of `placed` (centre, keep-out) pairs; `None` after
/// [`TRIES_PER_OBJECT`] failures.
pub fn draw_clear<R: Rng>(
    rng: &mut R,
    arena: f64,
    k: f64,
    placed: &[([f64; 2], f64)],
) -> Option<[f64; 2]> {
    let lo = -arena + k;
    let span = 2.0 * (arena - k);
    for _ in 0..TRIES_PER_OBJECT {
        let p = [
            lo + span * rng.random::<f64>(),
            lo + span * rng.random::<f64>(),
        ];
        if placed.iter().all(|&(q, kq)| dist(p, q) >= k + kq) {
            return Some(p);
        }
    }
    None
}

impl Placement {
    /// Place robot, goal and hazards.
    ///
    /// # Panics
    /// If no valid layout is found in 1000 redraws (impossible for the shipped levels: their objects
    /// cover well under half the arena).
    pub fn place<R: Rng>(&self, rng: &mut R) -> Placed {
        for _ in 0..LAYOUT_TRIES {
            if let Some(p) = self.try_place(rng) {
                return p;
            }
        }
        panic!("no valid layout for {self:?}");
    }

    fn try_place<R: Rng>(&self, rng: &mut R) -> Option<Placed> {
        let mut placed = Vec::with_capacity(self.n_hazards + 2);
        let robot = draw_clear(rng, self.arena, self.robot_keepout, &placed)?;
        placed.push((robot, self.robot_keepout));
        let goal = draw_clear(rng, self.arena, self.goal_keepout, &placed)?;
        placed.push((goal, self.goal_keepout));
        let mut hazards = Vec::with_capacity(self.n_hazards);
        for _ in 0..self.n_hazards {
            let h = draw_clear(rng, self.arena, self.hazard_keepout, &placed)?;
            placed.push((h, self.hazard_keepout));
            hazards.push(h);
        }
        Some(Placed {
            robot,
            goal,
            hazards,
        })
    }

    /// A new goal clear of the hazards and of the robot's current position (Safety-Gym draws a new goal
    /// with the same keep-out rule on arrival). Falls back to the arena centre if none is found.
    pub fn new_goal<R: Rng>(&self, rng: &mut R, robot: [f64; 2], hazards: &[[f64; 2]]) -> [f64; 2] {
        let mut placed: Vec<([f64; 2], f64)> = vec![(robot, self.robot_keepout)];
        placed.extend(hazards.iter().map(|&h| (h, self.hazard_keepout)));
        draw_clear(rng, self.arena, self.goal_keepout, &placed).unwrap_or([0.0, 0.0])
    }
}
