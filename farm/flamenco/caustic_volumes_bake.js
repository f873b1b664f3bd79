// SPDX-License-Identifier: GPL-3.0-or-later
//
// Flamenco 3 job type "caustic-volumes-bake": bakes Caustic Volumes irradiance textures on a farm.
// Install: copy this file into the `scripts` folder beside the flamenco-manager executable
// (see farm/README.md). One task per chunk of frames runs
//   {blender} {blenderArgs} --command caustic_volumes bake BLENDFILE --frames CHUNK --out OUT --chunk-report …
// ({blenderArgs} is the Manager's, "-b -y" by default; the bake opens BLENDFILE itself, so the
// command's own blendfile parameter is empty: Blender does not load the file a second time)
// (every chunk writes its images and per-frame records into OUT, its own report under
// OUT/.caustic_volumes/workers/), and a last task, after all of them, runs the same bake over
// every frame with --resume: it checks each frame's record and files, bakes again any frame
// that is missing or stale, and writes the one OUT/bake.json a single bake would.
// Every argument is its own element of an argument list (Flamenco runs no shell), so names with
// spaces or quotes reach Blender unchanged.

const JOB_TYPE = {
    label: "Caustic Volumes Bake",
    description: "Bake water caustics into each receiver's UV space, chunks of frames in parallel",
    settings: [
        // Settings for artists to determine:
        { key: "frames", type: "string", required: true,
          eval: "f'{C.scene.frame_start}-{C.scene.frame_end}'",
          evalInfo: { showLinkButton: true, description: "Scene frame range" },
          description: "Frames to bake, e.g. '1-250' or '1-10, 20-30' (frames ≥ 0)" },
        { key: "chunk_size", type: "int32", default: 8, propargs: { min: 1 }, visible: "submission",
          description: "Frames baked by one task (one Blender process)" },
        { key: "bake_output", type: "string", subtype: "dir_path", required: true, visible: "submission",
          eval: "str(abspath(C.scene.caustic_volumes.output_dir))",
          evalInfo: { showLinkButton: true, description: "The scene's Caustics output folder" },
          description: "Folder on shared storage for <receiver>/<frame>.exr and bake.json" },
        { key: "resolution", type: "int32", default: 512, propargs: { min: 1, max: 16384 },
          eval: "C.scene.caustic_volumes.resolution", visible: "submission",
          description: "Baked texture size in pixels (square)" },
        { key: "samples", type: "int32", default: 1, propargs: { min: 1, max: 16 },
          eval: "C.scene.caustic_volumes.samples", visible: "submission",
          description: "Average N×N points per texel" },
        { key: "scene", type: "string", default: "", eval: "C.scene.name", visible: "submission",
          evalInfo: { showLinkButton: true, description: "The scene being submitted" },
          description: "Scene of the blend file to bake (empty: the file's active scene)" },
        { key: "ior", type: "float", default: 0.0, propargs: { min: 0.0, max: 3.0 }, visible: "submission",
          description: "Water IOR (0: the water material's IOR, else the scene's Water IOR setting)" },
        { key: "backend", type: "string", choices: ["auto", "gpu", "cpu"], default: "auto", visible: "submission",
          description: "auto: the GPU where the worker has a hardware GPU, else the CPU; gpu; or cpu" },
        { key: "mode", type: "string", choices: ["auto", "vector", "intensity"], default: "auto", visible: "submission",
          description: "How beams are accumulated (see the README)" },
        { key: "water", type: "string", default: "", visible: "submission",
          description: "Water object (empty: Caustic Role or auto-detection)" },
        { key: "receivers", type: "string", default: "", visible: "submission",
          description: "Receiver objects, comma-separated (empty: roles or auto-detection)" },
        { key: "light", type: "string", default: "", visible: "submission",
          description: "Light object (empty: the scene's Light setting or its only sun/point/spot)" },
        { key: "previews", type: "bool", default: true, visible: "submission",
          description: "Write 8-bit PNG previews beside the EXR files" },
        { key: "extra_args", type: "string", default: "", visible: "submission",
          description: "More bake options, split like a shell command line, e.g. '--samples 2'" },

        // Automatically evaluated settings:
        { key: "blendfile", type: "string", required: true, visible: "web",
          description: "Path of the blend file to bake" },
    ],
};

// The Manager passes the settings as submitted and fills in no defaults (the Blender add-on does,
// other clients may not): every setting this script reads gets the job type's default here.
function withDefaults(given) {
    const settings = Object.assign({}, given);
    for (const setting of JOB_TYPE.settings) {
        if ((settings[setting.key] === undefined || settings[setting.key] === null) && "default" in setting) {
            settings[setting.key] = setting.default;
        }
    }
    for (const setting of JOB_TYPE.settings) {
        if (setting.required && (settings[setting.key] === undefined || settings[setting.key] === null)) {
            throw `the job has no ${setting.key} setting`;
        }
    }
    return settings;
}

function compileJob(job) {
    const settings = withDefaults(job.settings || {});
    if (!settings.bake_output) {
        throw "no bake_output folder given";
    }
    if (!settings.blendfile) {
        throw "no blendfile given";
    }
    const options = bakeOptions(settings);
    const bakeTasks = [];
    for (const chunk of frameChunker(settings.frames, settings.chunk_size)) {
        const task = author.Task(`bake-${chunk}`, "blender");
        task.addCommand(bakeCommand(settings, `${chunk}`, [...options, "--chunk-report"]));
        job.addTask(task);
        bakeTasks.push(task);
    }
    // The merge: a resumed bake of every frame reuses each chunk's intact frames (their records
    // and files are checked), bakes again what is missing or stale, and writes OUT/bake.json.
    const finish = author.Task("finish", "blender");
    const everyFrame = frameChunker(settings.frames, Number.MAX_SAFE_INTEGER)[0];  // sorted, no repeats
    finish.addCommand(bakeCommand(settings, `${everyFrame}`, [...options, "--resume"]));
    for (const task of bakeTasks) {
        finish.addDependency(task);
    }
    job.addTask(finish);
}

function bakeCommand(settings, frames, options) {
    return author.Command("blender-render", {
        exe: "{blender}",
        exeArgs: "{blenderArgs}",  // the Manager's Blender arguments ("-b -y" by default)
        argsBefore: [],
        blendfile: "",  // empty: not loaded before the command (the bake opens the file it is given)
        args: ["--command", "caustic_volumes", "bake", settings.blendfile,
               "--frames", frames, "--out", settings.bake_output, ...options],
    });
}

// The bake options every chunk shares, one argument list element per word.
function bakeOptions(settings) {
    const options = ["--resolution", `${settings.resolution}`, "--samples", `${settings.samples}`,
                     "--backend", settings.backend, "--mode", settings.mode];
    if (settings.ior > 0) {
        options.push("--ior", `${settings.ior}`);
    }
    for (const key of ["scene", "water", "receivers", "light"]) {
        if (settings[key]) {
            options.push(`--${key}`, settings[key]);
        }
    }
    if (!settings.previews) {
        options.push("--no-previews");
    }
    if (settings.extra_args) {
        options.push(...shellSplit(settings.extra_args));
    }
    return options;
}
