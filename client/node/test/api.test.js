'use strict';
// The API as a client written from proto/ and the READMEs meets it: model management, scene
// discovery, whole sessions in both tick modes, occupancy held from the stream against
// GetOccupancy, raw (wrapped) poses, rich errors and reflection through `buf curl`. Against a
// real foresight-server (FORESIGHT_SERVER_BIN); run by ctest as node_client_e2e.

const assert = require('node:assert/strict');
const {spawnSync} = require('node:child_process');
const path = require('node:path');
const {after, before, describe, it} = require('node:test');

const {Client, ForesightError, grpc, toyLibrary} = require('..');
const {startServer} = require('./server');

const BUF = path.join(__dirname, '..', 'node_modules', '.bin', 'buf');

// A fast CLIENT-mode session on the paper's scene.
function smallStart(overrides = {}) {
  return {
    model_id: 'toy',
    scene_id: 'pr2_two_cups',
    tick_mode: 'TICK_MODE_CLIENT',
    tick_period: 0.1,
    seed: 3,
    planner: {waypoints: 24, iterations: 5, rollouts: 6},
    ...overrides,
  };
}

// The toy library's first sideways reach as [{time, positions}].
function toyReach() {
  const reach = toyLibrary().trajectories.find((t) => t.class_index === 1);
  return reach.times.map((time, i) => ({time, positions: reach.positions.slice(12 * i, 12 * i + 12)}));
}

// Streams `motion` through a CLIENT session, one tick per 0.1 s of motion time; resolves to the
// ticks without their timings (which are wall-clock) and the session.
async function runSession(client, motion, start = smallStart()) {
  const session = await client.openSession(start);
  const ticks = [];
  let next = 0;
  for (let i = 0; i <= 12; i++) {
    const time = 0.1 * i;
    while (next < motion.length && motion[next].time <= time) {
      session.sendPose(motion[next].time, motion[next].positions);
      next++;
    }
    const tick = await session.tick(time);
    delete tick.timings;
    ticks.push(tick);
  }
  return {ticks, session};
}

describe('foresight.v1 from Node.js', () => {
  let server;
  let client;

  before(async () => {
    server = await startServer();
    client = new Client(server.address);
    await client.waitUntilServing();
    const {classNames, trajectories} = toyLibrary();
    await client.trainModel({
      model_id: 'toy', class_names: classNames, library_name: 'toy (Node test)', synthetic: true,
      options: {components: 3, seed: 1, samples_per_trajectory: 30, regression_samples: 20,
                voxel_size: 0.1, surface_step: 0.05},
    }, trajectories);
  });

  after(async () => {
    client.close();
    await server.stop();
  });

  it('lists and gets the trained model', async () => {
    const models = await client.listModels();
    assert.deepEqual(models.map((m) => m.model_id), ['toy']);
    const model = await client.getModel('toy');
    assert.deepEqual(model.classes.map((c) => c.name), ['forward', 'sideways']);
    assert.equal(model.dof_names.length, 12);
    // The defaults TrainingOptions states: calibrated, pelvis translation relative, hand expert.
    assert.equal(model.classifier.calibrated, true);
    assert.equal(model.classifier.features, 'CLASSIFIER_FEATURES_PELVIS_RELATIVE');
    assert.deepEqual(model.classifier.relative_dofs, ['PelvisTransX', 'PelvisTransY', 'PelvisTransZ']);
    assert.ok(model.classifier.hand_weight > 0 && model.classifier.hand_components > 0);
  });

  it('discovers the scenes, and a session echoes its scene\'s frames', async () => {
    const list = await client.listScenes();
    const ids = list.scenes.map((s) => s.scene_id);
    assert.ok(ids.includes('pr2_two_cups') && ids.includes('pr2_two_cups_facing'), ids.join());
    const scene = await client.getScene('pr2_two_cups');
    const file = JSON.parse(scene.json);
    assert.equal(scene.name, file.name);
    assert.deepEqual(scene.tasks.map((t) => t.name), file.robot.goals.map((g) => g.name));
    assert.deepEqual(scene.frames.human_frame, file.human.human_frame);
    assert.ok(Math.abs(scene.frames.robot_base.yaw - file.robot.mount.rpy[2]) < 1e-12);
    assert.equal(scene.frames.robot_base.x, file.robot.mount.position[0]);
    assert.deepEqual([scene.frames.workspace_min.x, scene.frames.workspace_max.z],
                     [file.workspace.min[0], file.workspace.max[2]]);
    const session = await client.openSession(smallStart());
    assert.deepEqual(session.started.frames, scene.frames);
    await session.close();
  });

  it('runs a whole CLIENT session: the held occupancy is what GetOccupancy serves', async () => {
    const {ticks, session} = await runSession(client, toyReach());
    assert.equal(ticks.length, 13);
    assert.ok(ticks[0].occupancy.keyframe, 'the first tick carries a keyframe');
    ticks.forEach((t, i) => {
      assert.equal(t.tick, i + 1);
      assert.ok(Math.abs(t.class_probabilities.reduce((a, b) => a + b) - 1) < 1e-9);
      assert.equal(t.task_costs.length, 2);
    });
    const last = ticks[ticks.length - 1];
    assert.ok(last.class_probabilities[1] > last.class_probabilities[0], 'a sideways reach');
    const served = await client.getOccupancy(session.sessionId, {full: true});
    assert.equal(served.tick, last.tick);
    assert.equal(served.voxel_count, session.occupancy.voxels.size);
    assert.ok(served.octomap.length > 0);
    assert.deepEqual(await session.close(), []);
  });

  it('gives the same ticks for the same seed and poses', async () => {
    const a = await runSession(client, toyReach());
    const b = await runSession(client, toyReach());
    await a.session.close();
    await b.session.close();
    assert.deepEqual(a.ticks, b.ticks);
  });

  it('unwraps streamed angles: a wrapped recording gives the ticks of the unwrapped one', async () => {
    // As a recording stores it: PelvisRotZ (DoF 3) and rElbowZ (DoF 11) wrapped into (-pi, pi]
    // after shifting them by a turn from the 10th posture on, so each jumps by 2 pi there. Its
    // unwrapped copy is what numpy.unwrap makes of it (the turn added back to the wrapped values).
    const turn = 2 * Math.PI;
    const wrapped = toyReach().map((p, i) => {
      const q = p.positions.slice();
      if (i >= 10) {
        q[3] -= turn;
        q[11] += turn;
      }
      return {time: p.time, positions: q};
    });
    const unwrapped = wrapped.map((p, i) => {
      const q = p.positions.slice();
      if (i >= 10) {
        q[3] += turn;
        q[11] -= turn;
      }
      return {time: p.time, positions: q};
    });
    const a = await runSession(client, unwrapped);
    const b = await runSession(client, wrapped);
    await a.session.close();
    await b.session.close();
    assert.deepEqual(b.ticks, a.ticks);
  });

  it('ticks a TIMED session on the server\'s clock and ends it OK on half-close', async () => {
    const session = await client.openSession(smallStart({tick_mode: 'TICK_MODE_TIMED'}));
    assert.equal(session.started.tick_mode, 'TICK_MODE_TIMED');
    assert.ok(session.started.planner.time_limit < session.started.tick_period,
              'the default budget leaves room for prediction and delivery');
    for (const p of toyReach()) session.sendPose(p.time, p.positions);
    const first = await session.readTick();
    const second = await session.readTick();
    assert.ok(second.tick > first.tick);
    assert.ok(second.time > first.time);
    await session.close();
  });

  it('decodes field violations and says each field once', async () => {
    const session = await client.openSession(smallStart());
    session.sendPose(0, [1, 2, 3]);
    await assert.rejects(session.readTick(), (e) => {
      assert.ok(e instanceof ForesightError);
      assert.equal(e.code, grpc.status.INVALID_ARGUMENT);
      assert.deepEqual(e.fields, ['pose.positions']);
      return true;
    });
    await assert.rejects(client.getScene('../x'), (e) => {
      assert.equal(e.code, grpc.status.INVALID_ARGUMENT);
      assert.deepEqual(e.fields, ['scene_id']);
      return true;
    });
    await assert.rejects(client.getScene('nope'), (e) => e.code === grpc.status.NOT_FOUND);
    await assert.rejects(client.uploadModel(Buffer.from('junk')), (e) => {
      assert.deepEqual(e.fields, ['bundle']);
      assert.equal(e.message, 'bundle: not a Foresight model bundle (bad magic)');
      return true;
    });
    await assert.rejects(client.openSession(smallStart({scene_id: undefined, scene_json: '{}'})),
                         (e) => {
                           assert.deepEqual(e.fields, ['start.scene_json']);
                           assert.ok(!e.message.includes('start.scene_json: start.scene_json'));
                           return true;
                         });
  });

  it('says why in the API\'s words when a pose goes back in time', async () => {
    const session = await client.openSession(smallStart());
    const reach = toyReach();
    session.sendPose(1.0, reach[0].positions);
    session.sendPose(0.5, reach[1].positions);
    await session.tick(1.0);
    assert.equal(session.diagnostics.length, 1);
    assert.equal(session.diagnostics[0].message,
                 'pose time 0.5 s is before the previous pose\'s 1 s; pose ignored');
    assert.deepEqual(session.diagnostics[0].field_violations.map((v) => v.field), ['pose.time']);
    await session.close();
  });

  it('runs the example session script', () => {
    const r = spawnSync(process.execPath,
                        [path.join(__dirname, '..', 'examples', 'session.js'), '--server',
                         server.address, '--model', 'toy'], {encoding: 'utf8', timeout: 300000});
    assert.equal(r.status, 0, r.stdout + r.stderr);
    assert.match(r.stdout, /^scene pr2_two_cups \(PR2TwoCups\)/m);
    assert.match(r.stdout, /^tick +1 /m);
    assert.match(r.stdout, /^GetOccupancy: /m);
  });

  it('is explorable through reflection with buf curl', () => {
    const list = spawnSync(BUF, ['curl', '--protocol', 'grpc', '--http2-prior-knowledge',
                                 '--list-services', `http://${server.address}`],
                           {encoding: 'utf8', timeout: 120000});
    assert.equal(list.status, 0, list.stderr);
    assert.match(list.stdout, /^foresight\.v1\.PlanningService$/m);
    assert.match(list.stdout, /^foresight\.v1\.ModelService$/m);
    const call = spawnSync(BUF, ['curl', '--protocol', 'grpc', '--http2-prior-knowledge', '-d',
                                 '{"scene_id": "pr2_two_cups"}',
                                 `http://${server.address}/foresight.v1.PlanningService/GetScene`],
                           {encoding: 'utf8', timeout: 120000});
    assert.equal(call.status, 0, call.stderr);
    assert.equal(JSON.parse(call.stdout).scene.name, 'PR2TwoCups');
  });
});

describe('a server started with --no-reflection and --max-sessions 1', () => {
  let server;
  let client;

  before(async () => {
    server = await startServer(['--no-reflection', '--max-sessions', '1']);
    client = new Client(server.address);
    await client.waitUntilServing();
  });

  after(async () => {
    client.close();
    await server.stop();
  });

  it('answers reflection with UNIMPLEMENTED', () => {
    const list = spawnSync(BUF, ['curl', '--protocol', 'grpc', '--http2-prior-knowledge',
                                 '--list-services', `http://${server.address}`],
                           {encoding: 'utf8', timeout: 120000});
    assert.notEqual(list.status, 0, list.stdout);
    assert.match(list.stderr, /unimplemented/i);
  });

  it('refuses a second session with ErrorInfo SESSION_CAP_REACHED', async () => {
    const {classNames, trajectories} = toyLibrary(3, 20);
    const model = await client.trainModel({
      model_id: 'toy', class_names: classNames,
      options: {components: 2, samples_per_trajectory: 20, regression_samples: 10,
                voxel_size: 0.1, surface_step: 0.05, calibrate: false,
                features: 'CLASSIFIER_FEATURES_ABSOLUTE', hand_weight: 0},
    }, trajectories);
    assert.deepEqual(model.classifier, {calibrated: false, features: 'CLASSIFIER_FEATURES_ABSOLUTE',
                                        relative_dofs: [], hand_weight: 0, hand_components: 0});
    const first = await client.openSession(smallStart());
    await assert.rejects(client.openSession(smallStart()), (e) => {
      assert.equal(e.code, grpc.status.RESOURCE_EXHAUSTED);
      assert.equal(e.reason, 'SESSION_CAP_REACHED');
      return true;
    });
    await first.close();
  });
});
