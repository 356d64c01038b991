//! The scene: the static set (enclosure of buildings, a few street objects)
//! and the pedestrians (their looks and their walks).
//!
//! World units are centimetres, Z up, ground at Z = 0, as in WILDTRACK.

use mvassoc_geometry::Camera;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// The WILDTRACK ground grid in world cm: X in [-300, 900), Y in [-900, 2700).
pub const GRID_X: (f64, f64) = (-300.0, 897.5);
pub const GRID_Y: (f64, f64) = (-900.0, 2697.5);
/// People keep this far inside the grid (cm).
pub const WALK_MARGIN: f64 = 60.0;
/// Smallest distance between two people's axes (cm): bodies never overlap.
pub const MIN_SEPARATION: f64 = 65.0;
/// Seconds between annotated frames (frame ids step by 5).
pub const FRAME_DT: f64 = 0.5;
/// Frame-id step between annotated frames, as in WILDTRACK.
pub const FRAME_ID_STEP: u32 = 5;

/// How a shirt is patterned (a function of the body's own surface coordinates).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Pattern {
    Plain,
    /// Horizontal stripes of the given period (cm).
    Stripes(f32),
    /// Checks of the given cell size (cm).
    Checks(f32),
    /// A different colour above the given fraction of the torso.
    TwoTone(f32),
    /// A rectangle of the second colour on the chest.
    Logo,
    /// Left and right halves in different colours.
    Halves,
    /// An open jacket: a front strip of the second colour.
    OpenJacket,
}

/// The appearance and body dimensions of one pedestrian (cm, linear RGB 0..1).
#[derive(Clone, Debug, PartialEq)]
pub struct Look {
    pub height: f64,
    pub leg_top: f64,
    pub torso_top: f64,
    /// Torso half-width across the shoulders and half-depth front to back.
    pub torso_a: f64,
    pub torso_b: f64,
    pub head_r: f64,
    pub leg_r: f64,
    /// Lateral distance of each leg's axis from the body axis.
    pub leg_offset: f64,
    pub arm_r: f64,
    /// Fore-aft amplitude of the legs' and arms' swing.
    pub stride: f64,
    pub shirt: [f32; 3],
    pub shirt2: [f32; 3],
    pub pattern: Pattern,
    pub trousers: [f32; 3],
    pub shoes: [f32; 3],
    pub skin: [f32; 3],
    pub hair: [f32; 3],
    /// Height (cm above the ground) where the sleeves end.
    pub sleeve_end: f64,
    /// Per-person seed of the fine texture.
    pub tex_seed: u32,
}

impl Look {
    /// Radius of a vertical cylinder around the axis that holds the whole body.
    pub fn bound_radius(&self) -> f64 {
        (self.torso_a + 2.0 * self.arm_r + 1.0).max(self.leg_offset + self.leg_r + self.stride)
    }
}

/// Where a person is at one annotated frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    /// Walking direction, radians (0 = +X).
    pub heading: f64,
    /// Gait phase, radians.
    pub phase: f64,
}

/// An axis-aligned box standing on the ground (street furniture).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Block {
    pub min: [f64; 3],
    pub max: [f64; 3],
    pub colour: [f32; 3],
    /// Colour of the top face (greenery of a planter, roof of a kiosk).
    pub top: [f32; 3],
}

/// One facade segment of the enclosure: `s0..s1` along its wall.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Facade {
    pub s0: f64,
    pub s1: f64,
    pub height: f64,
    pub colour: [f32; 3],
    pub window: [f32; 3],
    /// Window grid: horizontal spacing and floor height (cm).
    pub bay: f64,
    pub floor: f64,
}

/// The static set: a rectangular enclosure of buildings (`walls[0]` at
/// X = x0, `[1]` at X = x1, `[2]` at Y = y0, `[3]` at Y = y1), and blocks.
#[derive(Clone, Debug, PartialEq)]
pub struct Set {
    pub x0: f64,
    pub x1: f64,
    pub y0: f64,
    pub y1: f64,
    pub walls: [Vec<Facade>; 4],
    pub blocks: Vec<Block>,
    /// Unit vector towards the sun.
    pub sun: [f64; 3],
}

/// The whole scene: set, people and their poses per annotated frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Scene {
    pub set: Set,
    pub looks: Vec<Look>,
    /// `poses[frame][person]`.
    pub poses: Vec<Vec<Pose>>,
    /// When set, the people are these MakeHuman bodies (walking the same
    /// paths), not the looks' mannequins.
    pub humans: Option<std::sync::Arc<crate::human::cast::Cast>>,
}

/// A colour varied by `amount` (brightness and tint), as one crowd's copies of a colour differ.
pub(crate) fn jitter(rng: &mut ChaCha8Rng, c: [f32; 3], amount: f32) -> [f32; 3] {
    let k = 1.0 + rng.random_range(-amount..amount);
    c.map(|v| (v * k * (1.0 + rng.random_range(-amount * 0.5..amount * 0.5))).clamp(0.0, 1.0))
}

const SHIRTS: [[f32; 3]; 12] = [
    [0.60, 0.08, 0.07], // red
    [0.06, 0.09, 0.25], // navy
    [0.80, 0.80, 0.78], // white
    [0.05, 0.05, 0.05], // black
    [0.35, 0.35, 0.36], // grey
    [0.10, 0.35, 0.12], // green
    [0.80, 0.65, 0.08], // yellow
    [0.35, 0.55, 0.80], // light blue
    [0.85, 0.35, 0.05], // orange
    [0.30, 0.10, 0.40], // purple
    [0.35, 0.05, 0.10], // maroon
    [0.05, 0.40, 0.40], // teal
];
const TROUSERS: [[f32; 3]; 6] = [
    [0.05, 0.07, 0.16], // jeans
    [0.04, 0.04, 0.04], // black
    [0.25, 0.25, 0.26], // grey
    [0.55, 0.47, 0.32], // beige
    [0.22, 0.14, 0.08], // brown
    [0.12, 0.18, 0.35], // light jeans
];
const SKINS: [[f32; 3]; 4] = [[0.80, 0.60, 0.48], [0.65, 0.45, 0.32], [0.45, 0.30, 0.20], [0.25, 0.16, 0.10]];
const HAIRS: [[f32; 3]; 4] = [[0.05, 0.04, 0.03], [0.22, 0.13, 0.06], [0.55, 0.42, 0.22], [0.45, 0.45, 0.45]];

/// A second colour of a garment, from `palette`, that stands out from the
/// first: when the one drawn is within `min_diff` of it (summed over the
/// channels), the first darkened by `dark` (when light) or lightened instead.
pub(crate) fn contrasting(rng: &mut ChaCha8Rng, palette: &[[f32; 3]], first: [f32; 3], min_diff: f32, dark: f32) -> [f32; 3] {
    let i = rng.random_range(0..palette.len());
    let c = jitter(rng, palette[i], 0.08);
    if c.iter().zip(&first).map(|(a, b)| (a - b).abs()).sum::<f32>() < min_diff {
        first.map(|v| if v > 0.4 { v * dark } else { (v + 0.55).min(1.0) })
    } else {
        c
    }
}

/// An index below `n` skewed towards the first entries: a crowd has favourite colours.
pub(crate) fn pick_skewed(rng: &mut ChaCha8Rng, n: usize) -> usize {
    let u: f64 = rng.random();
    ((u * u) * n as f64) as usize % n
}

/// A random look; colours come from small palettes (the first colours more
/// often), so several people wear similar clothes, as in a real crowd.
pub fn random_look(rng: &mut ChaCha8Rng) -> Look {
    let height: f64 = rng.random_range(155.0..195.0);
    let s = height / 175.0;
    let head_r = 10.5 * s.sqrt();
    let pick = pick_skewed;
    let i1 = pick(rng, SHIRTS.len());
    let shirt = jitter(rng, SHIRTS[i1], 0.08);
    let shirt2 = contrasting(rng, &SHIRTS, shirt, 0.3, 0.35);
    let pattern = match rng.random_range(0..9) {
        0..=2 => Pattern::Plain,
        3 => Pattern::Stripes(rng.random_range(6.0..14.0)),
        4 => Pattern::Checks(rng.random_range(5.0..10.0)),
        5 => Pattern::TwoTone(rng.random_range(0.45..0.7)),
        6 => Pattern::Logo,
        7 => Pattern::Halves,
        _ => Pattern::OpenJacket,
    };
    let leg_top = 0.47 * height;
    let torso_top = height - 2.0 * head_r + 3.0;
    let long_sleeves = rng.random_bool(0.6);
    let it = pick(rng, TROUSERS.len());
    let trousers = jitter(rng, TROUSERS[it], 0.1);
    let is = rng.random_range(0..3);
    let shoes = jitter(rng, [[0.04, 0.04, 0.04], [0.7, 0.7, 0.7], [0.3, 0.15, 0.07]][is], 0.1);
    let ik = rng.random_range(0..SKINS.len());
    let skin = jitter(rng, SKINS[ik], 0.05);
    let ih = rng.random_range(0..HAIRS.len());
    let hair = jitter(rng, HAIRS[ih], 0.1);
    Look {
        height,
        leg_top,
        torso_top,
        torso_a: rng.random_range(17.0..21.0) * s,
        torso_b: rng.random_range(10.5..13.0) * s,
        head_r,
        leg_r: 6.8 * s,
        leg_offset: 8.0 * s,
        arm_r: 4.8 * s,
        stride: 11.0 * s,
        shirt,
        shirt2,
        pattern,
        trousers,
        shoes,
        skin,
        hair,
        sleeve_end: if long_sleeves { leg_top + 0.03 * height } else { torso_top - 0.17 * height },
        tex_seed: rng.random(),
    }
}

/// The enclosure and street furniture around the grid. The enclosure keeps
/// every camera inside it (with room to spare), so each view looks at the
/// ground, people, facades or sky beyond them, never at nothing.
pub fn build_set(cameras: &[Camera], rng: &mut ChaCha8Rng) -> Set {
    let (mut x0, mut x1, mut y0, mut y1) = (GRID_X.0, GRID_X.1, GRID_Y.0, GRID_Y.1);
    for c in cameras {
        let p = c.centre();
        x0 = x0.min(p.x);
        x1 = x1.max(p.x);
        y0 = y0.min(p.y);
        y1 = y1.max(p.y);
    }
    let pad = 700.0;
    let (x0, x1, y0, y1) = (x0 - pad, x1 + pad, y0 - pad, y1 + pad);
    let walls = [(y0, y1), (y0, y1), (x0, x1), (x0, x1)].map(|(s0, s1)| {
        let mut v = Vec::new();
        let mut s = s0 - 1000.0;
        while s < s1 + 1000.0 {
            let w = rng.random_range(900.0..2200.0);
            let base: [[f32; 3]; 6] =
                [[0.62, 0.55, 0.45], [0.55, 0.30, 0.22], [0.70, 0.70, 0.68], [0.40, 0.42, 0.45], [0.75, 0.68, 0.52], [0.35, 0.40, 0.30]];
            let bi = rng.random_range(0..base.len());
            let colour = jitter(rng, base[bi], 0.1);
            let glass: [[f32; 3]; 3] = [[0.10, 0.14, 0.20], [0.20, 0.25, 0.30], [0.06, 0.06, 0.08]];
            let gi = rng.random_range(0..glass.len());
            let window = jitter(rng, glass[gi], 0.1);
            v.push(Facade {
                s0: s,
                s1: s + w,
                height: rng.random_range(700.0..2400.0),
                colour,
                window,
                bay: rng.random_range(220.0..360.0),
                floor: rng.random_range(300.0..380.0),
            });
            s += w;
        }
        v
    });
    // Street furniture just outside the grid, away from the cameras.
    let mut blocks = Vec::new();
    let mut tries = 0;
    while blocks.len() < 10 && tries < 1000 {
        tries += 1;
        let planter = blocks.len() % 3 != 2;
        let (w, d, h) = if planter { (120.0, 120.0, 55.0) } else { (14.0, 14.0, 450.0) };
        let x = rng.random_range(x0 + 200.0..x1 - 200.0);
        let y = rng.random_range(y0 + 200.0..y1 - 200.0);
        let outside_grid = x + w < GRID_X.0 - 60.0 || x > GRID_X.1 + 60.0 || y + d < GRID_Y.0 - 60.0 || y > GRID_Y.1 + 60.0;
        let far_from_cameras = cameras.iter().all(|c| {
            let p = c.centre();
            (p.x - x - w / 2.0).hypot(p.y - y - d / 2.0) > 500.0
        });
        if outside_grid && far_from_cameras {
            let (colour, top) = if planter {
                ([0.55, 0.53, 0.50], [0.12, 0.30, 0.08])
            } else {
                ([0.15, 0.16, 0.17], [0.15, 0.16, 0.17])
            };
            blocks.push(Block { min: [x, y, 0.0], max: [x + w, y + d, h], colour, top });
        }
    }
    let (el, az) = (rng.random_range(0.75..1.0f64), rng.random_range(0.0..std::f64::consts::TAU));
    let sun = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
    Set { x0, x1, y0, y1, walls, blocks, sun }
}

/// One pedestrian's walker state during the simulation.
#[derive(Clone, Copy, Debug)]
struct Walker {
    x: f64,
    y: f64,
    heading: f64,
    speed: f64,
    turn: f64,
    travelled: f64,
}

/// Simulates `people` walkers over `frames` annotated frames: smooth random
/// paths (an Ornstein-Uhlenbeck turn rate) at 1.0-1.6 m/s inside the grid,
/// steering around each other and the grid's edge; a last hard constraint
/// keeps every two axes at least [`MIN_SEPARATION`] apart.
pub fn simulate(people: usize, frames: usize, rng: &mut ChaCha8Rng) -> Vec<Vec<Pose>> {
    simulate_with(people, frames, rng, &vec![false; people])
}

/// [`simulate`] where the people marked `standing` stay where they start
/// (the others steer around them). With nobody standing it draws the same
/// random numbers, so it gives the same walks.
pub fn simulate_with(people: usize, frames: usize, rng: &mut ChaCha8Rng, standing: &[bool]) -> Vec<Vec<Pose>> {
    let (ax0, ax1) = (GRID_X.0 + WALK_MARGIN, GRID_X.1 - WALK_MARGIN);
    let (ay0, ay1) = (GRID_Y.0 + WALK_MARGIN, GRID_Y.1 - WALK_MARGIN);
    let mut w: Vec<Walker> = Vec::with_capacity(people);
    let mut sep = 150.0;
    let mut tries = 0;
    while w.len() < people {
        tries += 1;
        if tries % 5000 == 0 {
            sep = (sep * 0.8f64).max(MIN_SEPARATION + 5.0);
        }
        let (x, y) = (rng.random_range(ax0..ax1), rng.random_range(ay0..ay1));
        if w.iter().any(|o| (o.x - x).hypot(o.y - y) < sep) {
            continue;
        }
        w.push(Walker {
            x,
            y,
            heading: rng.random_range(0.0..std::f64::consts::TAU),
            speed: rng.random_range(100.0..160.0),
            turn: 0.0,
            travelled: rng.random_range(0.0..140.0),
        });
    }
    const SUB: usize = 10;
    let dt = FRAME_DT / SUB as f64;
    let mut out = Vec::with_capacity(frames);
    for f in 0..frames {
        if f > 0 {
            for _ in 0..SUB {
                step(&mut w, dt, rng, (ax0, ax1, ay0, ay1), standing);
            }
        }
        out.push(
            w.iter()
                .map(|p| Pose { x: p.x, y: p.y, heading: p.heading, phase: p.travelled / MANNEQUIN_STEP * std::f64::consts::TAU })
                .collect(),
        );
    }
    out
}

fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let a = a.rem_euclid(t);
    if a > std::f64::consts::PI {
        a - t
    } else {
        a
    }
}

fn step(w: &mut [Walker], dt: f64, rng: &mut ChaCha8Rng, area: (f64, f64, f64, f64), standing: &[bool]) {
    let (ax0, ax1, ay0, ay1) = area;
    let n = w.len();
    let snapshot: Vec<Walker> = w.to_vec();
    for i in 0..n {
        if standing[i] {
            continue;
        }
        let me = snapshot[i];
        // Random smooth turning.
        let noise: f64 = rng.random_range(-1.0..1.0);
        let mut turn = me.turn * (-dt / 1.5f64).exp() + noise * 1.2 * dt.sqrt();
        let (hx, hy) = (me.heading.cos(), me.heading.sin());
        // Steering: away from the edge of the walking area and from people ahead.
        let mut sx = 0.0;
        let mut sy = 0.0;
        let edge = 250.0;
        let push = |d: f64| if d < edge { (edge - d) / edge } else { 0.0 };
        sx += push(me.x - ax0) - push(ax1 - me.x);
        sy += push(me.y - ay0) - push(ay1 - me.y);
        for (j, o) in snapshot.iter().enumerate() {
            if j == i {
                continue;
            }
            let (dx, dy) = (me.x - o.x, me.y - o.y);
            let d = dx.hypot(dy);
            if d < 220.0 && d > 1e-6 {
                // Stronger for people in front of me.
                let ahead = -(dx * hx + dy * hy) / d;
                let k = (220.0 - d) / 220.0 * (1.0 + ahead.max(0.0)) * 1.5;
                sx += dx / d * k;
                sy += dy / d * k;
            }
        }
        let s = sx.hypot(sy);
        if s > 1e-9 {
            let desired = (hy + sy * 2.0).atan2(hx + sx * 2.0);
            turn += wrap(desired - me.heading) * (s.min(1.5)) * 2.5 * dt;
        }
        turn = turn.clamp(-1.6, 1.6);
        let heading = wrap(me.heading + turn * dt);
        let speed = (me.speed + rng.random_range(-3.0..3.0f64)).clamp(100.0, 160.0);
        let p = &mut w[i];
        p.turn = turn;
        p.heading = heading;
        p.speed = speed;
        let (mx, my) = (speed * dt * heading.cos(), speed * dt * heading.sin());
        p.x = (p.x + mx).clamp(ax0, ax1);
        p.y = (p.y + my).clamp(ay0, ay1);
        p.travelled += mx.hypot(my);
    }
    // Hard constraint: nobody walks through anybody.
    for _ in 0..8 {
        let mut moved = false;
        for i in 0..n {
            for j in i + 1..n {
                let (dx, dy) = (w[i].x - w[j].x, w[i].y - w[j].y);
                let d = dx.hypot(dy);
                if d < MIN_SEPARATION && !(standing[i] && standing[j]) {
                    let (ux, uy) = if d > 1e-9 { (dx / d, dy / d) } else { (1.0, 0.0) };
                    // A standing person is not pushed: the walker steps aside by the whole overlap.
                    let (ci, cj) = match (standing[i], standing[j]) {
                        (true, _) => (0.0, MIN_SEPARATION - d + 0.02),
                        (_, true) => (MIN_SEPARATION - d + 0.02, 0.0),
                        _ => ((MIN_SEPARATION - d) / 2.0 + 0.01, (MIN_SEPARATION - d) / 2.0 + 0.01),
                    };
                    w[i].x = (w[i].x + ux * ci).clamp(ax0, ax1);
                    w[i].y = (w[i].y + uy * ci).clamp(ay0, ay1);
                    w[j].x = (w[j].x - ux * cj).clamp(ax0, ax1);
                    w[j].y = (w[j].y - uy * cj).clamp(ay0, ay1);
                    moved = true;
                }
            }
        }
        if !moved {
            break;
        }
    }
}

/// Builds the whole scene from a seed: the same seed gives the same scene.
pub fn build_scene(cameras: &[Camera], people: usize, frames: usize, seed: u64) -> Scene {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5157_4e54_6d76_6173);
    let set = build_set(cameras, &mut rng);
    let looks = (0..people).map(|_| random_look(&mut rng)).collect();
    let poses = simulate(people, frames, &mut rng);
    Scene { set, looks, poses, humans: None }
}

/// The scene of [`build_scene`] with MakeHuman people: their bodies and
/// outfits, and who stands still, drawn from a stream of their own (the set
/// and the starting places are those of the mannequin scene of the same
/// seed; the walks differ where they go around people standing), the
/// assets from the model cache `models` (fetched when absent).
pub fn build_human_scene(cameras: &[Camera], people: usize, frames: usize, seed: u64, models: Option<&std::path::Path>) -> Result<Scene, String> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x6875_6d61_6e73);
    // About one in eight stands still (waiting, talking); the others walk around them.
    let standing: Vec<bool> = (0..people).map(|_| rng.random_bool(0.125)).collect();
    let mut looks: Vec<crate::human::cast::HumanLook> = standing.iter().map(|&s| crate::human::cast::HumanLook::random(&mut rng, s)).collect();
    let mut scene = {
        let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x5157_4e54_6d76_6173);
        let set = build_set(cameras, &mut rng);
        let mannequins = (0..people).map(|_| random_look(&mut rng)).collect();
        let poses = simulate_with(people, frames, &mut rng, &standing);
        Scene { set, looks: mannequins, poses, humans: None }
    };
    // Faster walkers take longer steps (cadence near one cycle, two steps,
    // per second), within what the legs reach.
    if frames >= 2 {
        let span = (frames - 1) as f64 * FRAME_DT;
        for (i, l) in looks.iter_mut().enumerate().filter(|(i, _)| !standing[*i]) {
            let speed = (travelled(&scene.poses[frames - 1][i]) - travelled(&scene.poses[0][i])) / span / 100.0;
            l.stride_scale = (speed / NATIVE_STRIDE).clamp(1.15, 1.45);
        }
    }
    let lib = crate::human::cast::Library::load(models)?;
    scene.humans = Some(std::sync::Arc::new(crate::human::cast::Cast::build(lib, &looks)?));
    Ok(scene)
}

/// The walk cycle's own stride on MakeHuman's default body (m per cycle).
const NATIVE_STRIDE: f64 = 0.78;

/// The walked distance (cm) a pose's gait phase stands for.
pub fn travelled(pose: &Pose) -> f64 {
    pose.phase / std::f64::consts::TAU * MANNEQUIN_STEP
}

/// Distance (cm) of one mannequin gait cycle (the pose's phase is `travelled / this` turns).
pub const MANNEQUIN_STEP: f64 = 140.0;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::calib::wildtrack_cameras;

    #[test]
    fn walkers_keep_apart_stay_inside_and_walk_at_pedestrian_speed() {
        let scene = build_scene(&wildtrack_cameras(), 25, 40, 3);
        assert_eq!(scene.poses.len(), 40);
        let mut steps = Vec::new();
        for (f, poses) in scene.poses.iter().enumerate() {
            for (i, p) in poses.iter().enumerate() {
                assert!(p.x >= GRID_X.0 + WALK_MARGIN - 1e-9 && p.x <= GRID_X.1 - WALK_MARGIN + 1e-9);
                assert!(p.y >= GRID_Y.0 + WALK_MARGIN - 1e-9 && p.y <= GRID_Y.1 - WALK_MARGIN + 1e-9);
                for q in &poses[i + 1..] {
                    assert!((p.x - q.x).hypot(p.y - q.y) >= MIN_SEPARATION - 0.5, "frame {f}: people overlap");
                }
                if f > 0 {
                    let o = scene.poses[f - 1][i];
                    steps.push((p.x - o.x).hypot(p.y - o.y) / FRAME_DT);
                }
            }
        }
        steps.sort_by(f64::total_cmp);
        let median = steps[steps.len() / 2];
        assert!((100.0..=160.0).contains(&median), "median speed {median} cm/s");
        assert!(steps[steps.len() * 95 / 100] <= 165.0, "fast outliers");
        for l in &scene.looks {
            assert!((155.0..195.0).contains(&l.height));
        }
    }

    #[test]
    fn some_people_dress_alike_but_not_all() {
        let scene = build_scene(&wildtrack_cameras(), 25, 1, 0);
        let close = |a: [f32; 3], b: [f32; 3]| a.iter().zip(&b).map(|(x, y)| (x - y).abs()).sum::<f32>() < 0.15;
        let mut alike = 0;
        for (i, a) in scene.looks.iter().enumerate() {
            for b in &scene.looks[i + 1..] {
                alike += close(a.shirt, b.shirt) as usize;
            }
        }
        assert!(alike >= 3, "{alike} pairs of similar shirts");
        let distinct = scene.looks.iter().filter(|a| scene.looks.iter().filter(|b| close(a.shirt, b.shirt)).count() == 1).count();
        assert!(distinct >= 5, "only {distinct} people wear a shirt nobody else wears");
    }

    #[test]
    fn people_standing_stay_put_and_walkers_go_around_them() {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let standing: Vec<bool> = (0..20).map(|i| i % 5 == 0).collect();
        let poses = simulate_with(20, 30, &mut rng, &standing);
        for (f, frame) in poses.iter().enumerate() {
            for (i, p) in frame.iter().enumerate() {
                if standing[i] {
                    assert_eq!((p.x, p.y), (poses[0][i].x, poses[0][i].y), "person {i} moved at frame {f}");
                }
                for q in &frame[i + 1..] {
                    assert!((p.x - q.x).hypot(p.y - q.y) >= MIN_SEPARATION - 0.5, "frame {f}: people overlap");
                }
            }
        }
        // Nobody standing: the same walks as simulate's.
        let (mut a, mut b) = (ChaCha8Rng::seed_from_u64(9), ChaCha8Rng::seed_from_u64(9));
        assert_eq!(simulate(12, 10, &mut a), simulate_with(12, 10, &mut b, &[false; 12]));
    }

    #[test]
    fn the_enclosure_holds_every_camera() {
        let cams = wildtrack_cameras();
        let s = build_scene(&cams, 3, 1, 1).set;
        for c in &cams {
            let p = c.centre();
            assert!(p.x > s.x0 && p.x < s.x1 && p.y > s.y0 && p.y < s.y1);
        }
    }
}
