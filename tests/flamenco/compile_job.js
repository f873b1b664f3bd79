// Run a Flamenco 3 job type's compileJob(job) under Node with small stand-ins for what the
// Flamenco Manager gives job scripts (internal/manager/job_compilers: the `author` module,
// `path`, frameChunker, shellSplit, print), and print the authored tasks as JSON.
//
//   node compile_job.js JOB_TYPE.js JOB.json
//
// JOB.json: {"name": ..., "settings": {...}}, passed to compileJob as they are: like Flamenco's
// Manager, this fills in none of the job type's defaults (a setting missing from the job is
// undefined in the script). Output:
//   {"jobType": {...}, "tasks": [{"name", "type", "commands": [{"name", "parameters"}], "dependencies": [names]}]}
// A script that throws prints {"error": message} and exits 1.
"use strict";

const fs = require("fs");
const nodePath = require("path");
const vm = require("vm");

// author.Task / author.Command as in author.go (field names as the goja UncapFieldNameMapper shows them).
const author = {
    Task(name, type) {
        name = `${name}`.trim();
        type = `${type}`.trim();
        if (!name) throw new Error("author.Task(name, type): name is required");
        if (!type) throw new Error("author.Task(name, type): type is required");
        const task = {
            name, type, priority: 50, commands: [], dependencies: [],
            addCommand(command) { task.commands.push(command); },
            addDependency(other) { task.dependencies.push(other); },
        };
        return task;
    },
    Command(name, parameters, totalStepCount) {
        return { name, parameters, totalStepCount: totalStepCount || 0 };
    },
};

// frameChunker as js_globals.go: explode "A-B,C,D..E" into sorted unique frames, cut into
// chunks of chunkSize frames, merge each back ("1-8"; two consecutive frames become "3,4").
function frameChunker(frameRange, chunkSize) {
    frameRange = `${frameRange}`.trim();
    if (!frameRange) throw new Error(`invalid range "${frameRange}": empty range`);
    // goja converts the argument to an int like ToInteger: undefined and NaN become 0.
    chunkSize = Math.trunc(Number(chunkSize)) || 0;
    if (!(chunkSize >= 1)) throw new Error(`invalid chunk size, must be positive number: ${chunkSize}`);
    const frames = explode(frameRange);
    if (!frames.length) throw new Error(`invalid range "${frameRange}": empty range`);
    const chunks = [];
    for (let i = 0; i < frames.length; i += chunkSize) {
        chunks.push(merge(frames.slice(i, i + chunkSize)));
    }
    return chunks;
}

function explode(frameRange) {
    const frames = new Set();
    const parseInt64 = (text) => {
        if (!/^[+-]?\d+$/.test(text.trim())) throw new Error(`invalid range "${frameRange}": ${text}`);
        return Number(text.trim());
    };
    for (const part of frameRange.replaceAll("..", "-").split(",")) {
        const bounds = part.split("-");
        if (bounds.length === 1) {
            frames.add(parseInt64(bounds[0]));
        } else if (bounds.length === 2) {
            for (let f = parseInt64(bounds[0]); f <= parseInt64(bounds[1]); f++) frames.add(f);
        } else {
            throw new Error(`invalid range "${frameRange}": ${part}`);
        }
    }
    return [...frames].sort((a, b) => a - b);
}

function merge(frames) {
    const ranges = [];
    const append = (from, to) => {
        if (from === to) ranges.push(`${from}`);
        else if (from + 1 === to) ranges.push(`${from}`, `${to}`);
        else ranges.push(`${from}-${to}`);
    };
    let start = frames[0];
    let previous = frames[0];
    for (const frame of frames) {
        if (frame > previous + 1) {
            append(start, previous);
            start = frame;
        }
        previous = frame;
    }
    append(start, previous);
    return ranges.join(",");
}

// shellSplit as github.com/google/shlex: words split at whitespace; '…' literal; "…" with
// backslash escapes; a backslash outside quotes escapes the next character; # starts a comment.
function shellSplit(text) {
    const words = [];
    let word = null;
    let i = 0;
    while (i < text.length) {
        const c = text[i];
        if (/\s/.test(c)) {
            if (word !== null) { words.push(word); word = null; }
            i++;
        } else if (c === "#" && word === null) {
            while (i < text.length && text[i] !== "\n") i++;
        } else if (c === "'") {
            const end = text.indexOf("'", i + 1);
            if (end < 0) throw new Error("EOF found when expecting closing quote");
            word = (word || "") + text.slice(i + 1, end);
            i = end + 1;
        } else if (c === '"') {
            word = word || "";
            i++;
            while (true) {
                if (i >= text.length) throw new Error("EOF found when expecting closing quote");
                if (text[i] === '"') { i++; break; }
                if (text[i] === "\\" && i + 1 < text.length) { word += text[i + 1]; i += 2; continue; }
                word += text[i++];
            }
        } else if (c === "\\") {
            if (i + 1 >= text.length) throw new Error("EOF found after escape character");
            word = (word || "") + text[i + 1];
            i += 2;
        } else {
            word = (word || "") + c;
            i++;
        }
    }
    if (word !== null) words.push(word);
    return words;
}

// Flamenco's `path` module (js_path.go) works on forward-slash paths.
const path = {
    join: (...parts) => nodePath.posix.join(...parts),
    dirname: (p) => nodePath.posix.dirname(p),
    basename: (p) => nodePath.posix.basename(p),
    stem: (p) => nodePath.posix.basename(p, nodePath.posix.extname(p)),
};

function main([scriptFile, jobFile]) {
    const sandbox = {
        author, path, frameChunker, shellSplit,
        frameCount: (range) => explode(`${range}`.trim()).length,
        formatTimestampLocal: (date) => new Date(date).toISOString(),
        print: (...args) => process.stderr.write(args.map(String).join(" ") + "\n"),
        alert: (...args) => process.stderr.write("alert: " + args.map(String).join(" ") + "\n"),
    };
    const context = vm.createContext(sandbox);
    vm.runInContext(fs.readFileSync(scriptFile, "utf8"), context, { filename: scriptFile });
    const jobType = vm.runInContext("JOB_TYPE", context);
    const given = JSON.parse(fs.readFileSync(jobFile, "utf8"));
    const settings = Object.assign({}, given.settings);
    const tasks = [];
    const job = {
        name: given.name || "job", settings, metadata: {}, created: new Date(0),
        addTask(task) { tasks.push(task); },
    };
    try {
        context.compileJob(job);
    } catch (error) {
        process.stdout.write(JSON.stringify({ error: String(error && error.message || error) }) + "\n");
        process.exit(1);
    }
    const out = tasks.map((task) => ({
        name: task.name,
        type: task.type,
        commands: task.commands.map((c) => ({ name: c.name, parameters: c.parameters })),
        dependencies: task.dependencies.map((d) => d.name),
    }));
    process.stdout.write(JSON.stringify({ jobType, tasks: out }, null, 1) + "\n");
}

main(process.argv.slice(2));
