'use strict';
// foresight-client: a small Node.js client of the Foresight gRPC API (package foresight.v1).
//
// It loads the .proto files of the repository's proto/ directory at run time with
// @grpc/proto-loader (no generated code), so it is also an example of what any gRPC client needs
// from the published API: the proto files and the rules in their comments. Every method maps to
// one RPC; errors are rejected with a ForesightError that carries the server's
// google.rpc.BadRequest field violations and google.rpc.ErrorInfo reason.
//
// Field names are the proto's (snake_case), enums are their names ('TICK_MODE_CLIENT'), 64-bit
// integers are JavaScript numbers and bytes are Buffers.

const fs = require('fs');
const path = require('path');
const grpc = require('@grpc/grpc-js');
const protoLoader = require('@grpc/proto-loader');
const protobuf = require('protobufjs');

// Where the API's .proto files are: FORESIGHT_PROTO_DIR, else this repository's proto/.
const PROTO_DIR = process.env.FORESIGHT_PROTO_DIR || path.resolve(__dirname, '..', '..', 'proto');

const LOADER_OPTIONS = {
  keepCase: true,
  longs: Number,
  enums: String,
  bytes: Buffer,
  defaults: true,
  oneofs: true,
  includeDirs: [PROTO_DIR],
};

// The 12 human DoF in the order of every posture (geometry.proto).
const DOF_NAMES = [
  'PelvisTransX', 'PelvisTransY', 'PelvisTransZ', 'PelvisRotZ', 'TorsoX', 'TorsoY', 'TorsoZ',
  'rShoulderX', 'rShoulderZ', 'rShoulderY', 'rArmTrans', 'rElbowZ',
];

let api = null;
// The loaded services and the rich-error message types, once per process.
function loadApi() {
  if (api) return api;
  const files = ['foresight/v1/model_service.proto', 'foresight/v1/planning_service.proto'];
  const definition = protoLoader.loadSync(files, LOADER_OPTIONS);
  const loaded = grpc.loadPackageDefinition(definition);
  const root = new protobuf.Root();
  root.resolvePath = (_origin, target) => path.join(PROTO_DIR, target);
  root.loadSync(['google/rpc/status.proto', 'google/rpc/error_details.proto'], {keepCase: true});
  api = {
    ModelService: loaded.foresight.v1.ModelService,
    PlanningService: loaded.foresight.v1.PlanningService,
    Status: root.lookupType('google.rpc.Status'),
    BadRequest: root.lookupType('google.rpc.BadRequest'),
    ErrorInfo: root.lookupType('google.rpc.ErrorInfo'),
  };
  return api;
}

// A failed call: the gRPC status code (a number, grpc.status.*) and its name, the message, the
// BadRequest field violations ([{field, description}]) and the ErrorInfo reason and metadata.
class ForesightError extends Error {
  constructor(code, message, violations = [], reason = '', metadata = {}) {
    super(message);
    this.name = 'ForesightError';
    this.code = code;
    this.codeName = Object.keys(grpc.status).find((k) => grpc.status[k] === code) || String(code);
    this.violations = violations;
    this.fields = violations.map((v) => v.field);
    this.reason = reason;
    this.errorMetadata = metadata;
  }
}

// The ForesightError of a grpc-js error (or status object), decoding the details the server
// sends in the grpc-status-details-bin trailer (a google.rpc.Status).
function decodeError(err) {
  const {Status, BadRequest, ErrorInfo} = loadApi();
  const violations = [];
  let reason = '';
  let metadata = {};
  const details = err.metadata ? err.metadata.get('grpc-status-details-bin') : [];
  for (const bin of details) {
    const status = Status.decode(bin);
    for (const any of status.details) {
      if (any.type_url.endsWith('/google.rpc.BadRequest')) {
        for (const v of BadRequest.decode(any.value).field_violations) {
          violations.push({field: v.field, description: v.description});
        }
      } else if (any.type_url.endsWith('/google.rpc.ErrorInfo')) {
        const info = ErrorInfo.decode(any.value);
        reason = info.reason;
        metadata = {...info.metadata};
      }
    }
  }
  return new ForesightError(err.code, err.details || err.message || '', violations, reason,
                            metadata);
}

// Wraps a unary call in a promise rejected with a ForesightError.
function unary(client, method, request, deadlineSeconds) {
  return new Promise((resolve, reject) => {
    const options = {deadline: new Date(Date.now() + 1000 * deadlineSeconds)};
    client[method](request, options, (err, response) => {
      if (err) reject(decodeError(err));
      else resolve(response);
    });
  });
}

// Messages of a server stream, read in order with `await next()`; `next()` resolves to null at
// the stream's end and rejects with a ForesightError when the call fails.
class StreamReader {
  constructor(call) {
    this.queue = [];
    this.waiters = [];
    this.done = false;
    this.error = null;
    call.on('data', (m) => this.push(m));
    call.on('error', (err) => this.finish(decodeError(err)));
    call.on('end', () => this.finish(null));
  }

  push(message) {
    const waiter = this.waiters.shift();
    if (waiter) waiter.resolve(message);
    else this.queue.push(message);
  }

  finish(error) {
    if (this.done) return;
    this.done = true;
    this.error = error;
    for (const w of this.waiters.splice(0)) {
      if (error) w.reject(error);
      else w.resolve(null);
    }
  }

  next() {
    if (this.queue.length > 0) return Promise.resolve(this.queue.shift());
    if (this.done) return this.error ? Promise.reject(this.error) : Promise.resolve(null);
    return new Promise((resolve, reject) => this.waiters.push({resolve, reject}));
  }
}

// What a client holds of a session's streamed occupancy: voxel index -> probability, patched by
// every OccupancyUpdate (a keyframe replaces the set; a delta updates its voxels and removes those
// sent below the threshold, and must apply to the version held).
class HeldOccupancy {
  constructor() {
    this.voxels = new Map();
    this.version = 0;
    this.valid = false;
  }

  // Applies one update; throws when a delta does not apply to what is held (the client then
  // sends a KeyframeRequest).
  apply(update) {
    if (!update.keyframe && (!this.valid || update.base_version !== this.version)) {
      throw new Error(`delta on version ${update.base_version}, holding ${this.version}`);
    }
    if (update.keyframe) this.voxels.clear();
    update.voxel_indices.forEach((index, i) => {
      const p = update.probabilities[i];
      if (p < update.threshold) this.voxels.delete(index);
      else this.voxels.set(index, p);
    });
    this.version = update.version;
    this.valid = true;
  }
}

// One planning session (PlanningService.Session). Open it with Client.openSession.
class Session {
  constructor(call) {
    this.call = call;
    this.reader = new StreamReader(call);
    this.started = null;
    this.occupancy = new HeldOccupancy();
    this.diagnostics = [];
    this.octomaps = [];
    this.seq = 0;
  }

  get sessionId() {
    return this.started ? this.started.session_id : '';
  }

  send(request) {
    this.seq += 1;
    this.call.write({seq: this.seq, ...request});
  }

  // One human posture: `positions` the 12 DoF (DOF_NAMES order; m, rad), `time` in s.
  sendPose(time, positions) {
    this.send({pose: {time, positions}});
  }

  // EXECUTION_MODE_REPORTED: the robot's measured joint positions (rad, robot joint order).
  sendRobotState(time, positions) {
    this.send({robot_state: {time, positions}});
  }

  requestKeyframe() {
    this.send({keyframe: {}});
  }

  // TICK_MODE_CLIENT: computes one tick now (at session time `time`, s, or the previous tick's
  // plus the period when undefined) and resolves to its TickUpdate.
  async tick(time) {
    this.send({tick: time === undefined ? {} : {time}});
    return this.readTick();
  }

  // The next TickUpdate (applied to `occupancy`); null when the session ended. Diagnostics met on
  // the way are kept in `diagnostics`.
  async readTick() {
    for (;;) {
      const m = await this.reader.next();
      if (m === null) return null;
      if (m.response === 'tick') {
        this.occupancy.apply(m.tick.occupancy);
        return m.tick;
      }
      if (m.response === 'diagnostic') this.diagnostics.push(m.diagnostic);
      if (m.response === 'octomap') this.octomaps.push(m.octomap);
    }
  }

  // Half-closes the stream and resolves to the ticks the server still sent, once it ended the
  // call with OK (rejects with its error otherwise).
  async close() {
    this.call.end();
    const rest = [];
    for (let t = await this.readTick(); t !== null; t = await this.readTick()) rest.push(t);
    return rest;
  }

  // Ends the call from the client side (the server sees CANCELLED).
  cancel() {
    this.call.cancel();
  }
}

// A connection to one Foresight server.
class Client {
  // `address`: "HOST:PORT". `credentials`: grpc.credentials.createSsl(...) for TLS; default
  // insecure (a loopback server).
  constructor(address, {credentials = grpc.credentials.createInsecure(), deadline = 60} = {}) {
    const {ModelService, PlanningService} = loadApi();
    this.models = new ModelService(address, credentials);
    // One connection for both services.
    this.planning = new PlanningService(address, credentials,
                                        {channelOverride: this.models.getChannel()});
    this.deadline = deadline;
  }

  close() {
    this.models.close();
  }

  // Resolves once the server answers ListModels (it is UNAVAILABLE while it loads its models).
  async waitUntilServing(timeoutSeconds = 30) {
    const until = Date.now() + 1000 * timeoutSeconds;
    for (;;) {
      try {
        await this.listModels();
        return;
      } catch (e) {
        if (e.code !== grpc.status.UNAVAILABLE || Date.now() > until) throw e;
        await new Promise((r) => setTimeout(r, 100));
      }
    }
  }

  async listModels() {
    return (await unary(this.models, 'ListModels', {}, this.deadline)).models;
  }

  async getModel(modelId) {
    return (await unary(this.models, 'GetModel', {model_id: modelId}, this.deadline)).model;
  }

  async uploadModel(bundle, modelId = '') {
    const r = await unary(this.models, 'UploadModel', {model_id: modelId, bundle}, this.deadline);
    return r.model;
  }

  async deleteModel(modelId) {
    await unary(this.models, 'DeleteModel', {model_id: modelId}, this.deadline);
  }

  // Trains a model (ModelService.TrainModel): `start` a TrainModelStart, `trajectories`
  // TrainingTrajectory messages. Resolves to the stored Model.
  async trainModel(start, trajectories) {
    const call = this.models.TrainModel({deadline: new Date(Date.now() + 600000)});
    const reader = new StreamReader(call);
    call.write({start});
    for (const t of trajectories) call.write({trajectory: t});
    call.end();
    let model = null;
    for (let m = await reader.next(); m !== null; m = await reader.next()) {
      if (m.response === 'model') model = m.model;
    }
    if (!model) throw new ForesightError(grpc.status.UNKNOWN, 'TrainModel ended without a model');
    return model;
  }

  // The scenes of the server's scenes directory (PlanningService.ListScenes).
  async listScenes() {
    return unary(this.planning, 'ListScenes', {}, this.deadline);
  }

  // One scene, with its file text (PlanningService.GetScene).
  async getScene(sceneId) {
    return (await unary(this.planning, 'GetScene', {scene_id: sceneId}, this.deadline)).scene;
  }

  // A live session's occupancy as an OctoMap file (PlanningService.GetOccupancy).
  async getOccupancy(sessionId, {full = false, threshold = 0} = {}) {
    return unary(this.planning, 'GetOccupancy', {
      session_id: sessionId,
      format: full ? 'OCTOMAP_FORMAT_FULL' : 'OCTOMAP_FORMAT_BINARY',
      occupancy_threshold: threshold,
    }, this.deadline);
  }

  // Starts a planning session with `start` (a SessionStart) and resolves once the server sent
  // SessionStarted (rejects with the server's error when it refuses the start).
  async openSession(start) {
    const session = new Session(this.planning.Session());
    session.call.write({seq: 0, start});
    const first = await session.reader.next();
    if (first === null) throw new ForesightError(grpc.status.UNKNOWN, 'session ended at once');
    if (first.response !== 'started') {
      session.cancel();
      throw new ForesightError(grpc.status.UNKNOWN, `expected started, got ${first.response}`);
    }
    session.started = first.started;
    return session;
  }
}

// A raw recording (CSV with a header naming "t" and the 12 DoF, as the iros8-raw files) as
// [{time, positions}], the angles as recorded (the server unwraps them).
function loadRawMotion(file) {
  const lines = fs.readFileSync(file, 'utf8').split(/\r?\n/).filter((l) => l.trim() !== '');
  const header = lines[0].split(',').map((h) => h.trim());
  const columns = DOF_NAMES.map((n) => header.indexOf(n));
  const t = header.indexOf('t');
  if (t < 0 || columns.includes(-1)) throw new Error(`${file}: header lacks t or a DoF column`);
  return lines.slice(1).map((line) => {
    const cells = line.split(',');
    return {time: Number(cells[t]), positions: columns.map((c) => Number(cells[c]))};
  });
}

// A clearly synthetic two-class library for demos and tests: from a fixed rest posture the right
// arm reaches forward (class 0) or sideways (class 1) along a minimum-jerk profile, with a small
// deterministic wobble per trajectory. Returns {classNames, trajectories} with trajectories as
// TrainingTrajectory messages.
function toyLibrary(perClass = 5, postures = 30) {
  const rest = [-0.18, -1.83, 0.76, 1.25, 0.1, 0.03, 0.0, 1.33, -0.18, -0.37, 0.1, 0.4];
  const trajectories = [];
  for (let c = 0; c < 2; c++) {
    for (let n = 0; n < perClass; n++) {
      const wobble = 0.01 * Math.sin(1.7 * n + 0.3 * c);
      const positions = [];
      const times = [];
      for (let i = 0; i < postures; i++) {
        const s = i / (postures - 1);
        const phase = s * s * s * (10 - 15 * s + 6 * s * s);
        const q = rest.slice();
        q[7] -= (0.8 + wobble) * phase;
        q[8] += (c === 0 ? 0.6 : -0.4) * phase + wobble;
        q[11] += 0.5 * phase;
        positions.push(...q);
        times.push(0.04 * i);
      }
      trajectories.push({class_index: c, positions, times, source: `toy_${c}_${n}`});
    }
  }
  return {classNames: ['forward', 'sideways'], trajectories};
}

module.exports = {
  Client,
  Session,
  HeldOccupancy,
  ForesightError,
  DOF_NAMES,
  PROTO_DIR,
  decodeError,
  loadApi,
  loadRawMotion,
  toyLibrary,
  grpc,
};
