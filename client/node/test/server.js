'use strict';
// A real foresight-server process on a free loopback port, for the tests: FORESIGHT_SERVER_BIN
// names the binary (ctest sets it). stop() sends SIGTERM and resolves to the exit code.

const {spawn} = require('child_process');
const fs = require('fs');
const os = require('os');
const path = require('path');

async function startServer(extraArgs = []) {
  const bin = process.env.FORESIGHT_SERVER_BIN;
  if (!bin) throw new Error('FORESIGHT_SERVER_BIN is not set');
  const dir = fs.mkdtempSync(path.join(os.tmpdir(), 'foresight-node-'));
  const models = path.join(dir, 'models');
  fs.mkdirSync(models);
  const portFile = path.join(dir, 'port');
  const logFile = path.join(dir, 'server.log');
  const log = fs.openSync(logFile, 'w');
  const child = spawn(bin, ['--models', models, '--listen', '127.0.0.1:0', '--port-file', portFile,
                            ...extraArgs], {stdio: ['ignore', log, log]});
  const exited = new Promise((resolve) => child.on('exit', (code, signal) => resolve({code, signal})));
  const readLog = () => fs.readFileSync(logFile, 'utf8');
  const until = Date.now() + 60000;
  while (!fs.existsSync(portFile) || fs.readFileSync(portFile, 'utf8').trim() === '') {
    if (child.exitCode !== null || Date.now() > until) {
      throw new Error(`foresight-server did not start:\n${readLog()}`);
    }
    await new Promise((r) => setTimeout(r, 20));
  }
  const address = `127.0.0.1:${fs.readFileSync(portFile, 'utf8').trim()}`;
  return {
    address,
    models,
    log: readLog,
    async stop() {
      child.kill('SIGTERM');
      const {code} = await exited;
      fs.closeSync(log);
      const text = readLog();
      fs.rmSync(dir, {recursive: true, force: true});
      if (code !== 0) throw new Error(`foresight-server exited with ${code}:\n${text}`);
    },
  };
}

module.exports = {startServer};
