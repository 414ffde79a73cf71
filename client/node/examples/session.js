#!/usr/bin/env node
'use strict';
// Runs one whole TICK_MODE_CLIENT planning session against a Foresight server:
//
//   node client/node/examples/session.js --server 127.0.0.1:50051 --model toy
//   ... --motion ../shared/data/mainprice2013/iros8-raw/motion_130.csv   # a recorded motion
//
// Finds the scene (GetScene: its frames and tasks), streams a human motion pose by pose (a raw
// recording "t,...,<DoF>" CSV as it is, or the toy library's first sideways reach), asks for a
// tick every --period s of motion time and prints per tick the class posterior, the best task and
// the occupancy the client holds; at the end it checks the held occupancy against GetOccupancy.
// Exit 0 when the session ends cleanly, 1 on a server error, 2 on a bad command line.

const {Client, ForesightError, loadRawMotion, toyLibrary} = require('..');

function parseArgs(argv) {
  const args = {
    server: '127.0.0.1:50051', model: '', scene: 'pr2_two_cups', motion: '', period: 0.1,
    seed: 1, waypoints: 24, iterations: 5, wait: 30,
  };
  for (let i = 0; i < argv.length; i++) {
    const key = argv[i].replace(/^--/, '');
    if (key === 'help') return null;
    if (!(key in args) || i + 1 >= argv.length) throw new Error(`unknown or incomplete ${argv[i]}`);
    const value = argv[++i];
    args[key] = typeof args[key] === 'number' ? Number(value) : value;
    if (Number.isNaN(args[key])) throw new Error(`${argv[i - 1]} needs a number`);
  }
  if (!args.model) throw new Error('--model ID is required');
  return args;
}

function toyMotion() {
  const {trajectories} = toyLibrary();
  const reach = trajectories.find((t) => t.class_index === 1);
  return reach.times.map((time, i) => ({time, positions: reach.positions.slice(12 * i, 12 * i + 12)}));
}

async function run(args) {
  const motion = args.motion ? loadRawMotion(args.motion) : toyMotion();
  const client = new Client(args.server);
  try {
    await client.waitUntilServing(args.wait);
    const scene = await client.getScene(args.scene);
    const hf = scene.frames.human_frame;
    console.log(`scene ${scene.scene_id} (${scene.name}): tasks ${scene.tasks.map((t) => t.name)}, ` +
                `recording frame at (${hf.x}, ${hf.y}, ${hf.z}) yaw ${hf.yaw} in W`);
    const session = await client.openSession({
      model_id: args.model,
      scene_id: args.scene,
      tick_mode: 'TICK_MODE_CLIENT',
      tick_period: args.period,
      seed: args.seed,
      label: 'examples/session.js',
      planner: {waypoints: args.waypoints, iterations: args.iterations},
    });
    const names = session.started.model.classes.map((c) => c.name);
    console.log(`session ${session.sessionId}: model ${args.model} classes ${names}`);
    const t0 = motion[0].time;
    const end = motion[motion.length - 1].time;
    let next = 0;
    let tick = null;
    for (let time = t0; ; time += args.period) {
      while (next < motion.length && motion[next].time <= time) {
        session.sendPose(motion[next].time, motion[next].positions);
        next++;
      }
      tick = await session.tick(time);
      const p = tick.class_probabilities;
      const best = p.indexOf(Math.max(...p));
      const plan = tick.best ? `${tick.best.task_name} (${tick.best.trajectory.points.length} points)` : 'none';
      console.log(`tick ${String(tick.tick).padStart(3)} t=${tick.time.toFixed(2)} s ` +
                  `poses=${tick.poses_received} best class ${names[best]} p=${p[best].toFixed(3)} ` +
                  `plan ${plan} occupancy ${tick.occupancy.keyframe ? 'keyframe' : 'delta'} ` +
                  `held ${session.occupancy.voxels.size} voxels`);
      if (time > end) break;
    }
    const served = await client.getOccupancy(session.sessionId);
    console.log(`GetOccupancy: tick ${served.tick}, ${served.voxel_count} voxels ` +
                `(held ${session.occupancy.voxels.size})`);
    await session.close();
    for (const d of session.diagnostics) console.log(`diagnostic seq ${d.seq}: ${d.message}`);
    return served.voxel_count === session.occupancy.voxels.size ? 0 : 1;
  } finally {
    client.close();
  }
}

let args;
try {
  args = parseArgs(process.argv.slice(2));
} catch (e) {
  console.error(`error: ${e.message} (see --help)`);
  process.exit(2);
}
if (args === null) {
  console.log(require('fs').readFileSync(__filename, 'utf8').split('\n').slice(2, 13)
      .map((l) => l.replace(/^\/\/ ?/, '')).join('\n'));
  process.exit(0);
}
run(args).then((code) => process.exit(code), (e) => {
  if (e instanceof ForesightError) {
    console.error(`error: ${e.codeName}: ${e.message}` +
                  (e.fields.length ? ` (fields ${e.fields.join(', ')})` : ''));
  } else {
    console.error(`error: ${e.message}`);
  }
  process.exit(1);
});
