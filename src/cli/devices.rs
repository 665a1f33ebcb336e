//! `lams devices`: the input devices lams can see (gilrs' pads and evdev's devices) with the
//! mapping each would get; `--watch DEVICE` shows a device's raw events live beside what lams
//! makes of them; `--write-mapping DEVICE` writes a starting mapping from what it reports.

use super::load_config;
#[cfg(feature = "evdev")]
use crate::input::mapping;
use crate::input::mapping::Verdict;
use crate::input::{Choice, InputOptions, Mapping};
use crate::session::settings::InputMode;
use crate::store::config::Config;
use clap::Args;
use color_eyre::eyre::{Result, eyre};
use std::path::{Path, PathBuf};

/// `--input` and `--input-device`: what `lams run` and the study's run share.
#[derive(Args, Clone, Default)]
pub struct InputArgs {
    /// How the person drives, or the input mapping: `scanning` (one or two switches; the
    /// keyboard's switch key, or a mapped device's), `one-axis`, or a mapping's name (built in:
    /// xbox, xbox-adaptive, hid-joystick, wheelchair-mouse, breeze-mouse, breeze-keyboard,
    /// breeze-joystick, breeze-pressure; or <config dir>/inputs/NAME.toml); or `sim`: no
    /// device, the bench's simulated participant drives in real time (seeded by --sim-seed),
    /// for demos and unattended runs (docs/soak.md). Default: the config's [input]; without it
    /// each device gets the mapping that matches it.
    #[arg(long, value_name = "NAME")]
    pub input: Option<String>,
    /// With --input sim: the seed of the simulated participant's choices.
    #[arg(long, value_name = "N", default_value_t = 1)]
    pub sim_seed: u64,
    /// The one device to open with the mapping: a path (/dev/input/event5), a vendor:product
    /// or part of its name (see `lams devices`).
    #[arg(long, value_name = "DEVICE")]
    pub input_device: Option<String>,
}

/// `--input`'s name for the scripted participant.
pub const SIM: &str = "sim";

impl InputArgs {
    /// The input devices' options, with `config`'s `[input]` under the flags; sets
    /// `config.input.mode` from `--input scanning|one-axis` or the mapping's own `mode`.
    pub fn resolve(&self, config: &mut Config, config_dir: Option<&Path>) -> Result<InputOptions> {
        let name = self.input.clone().or_else(|| config.input.mapping.clone());
        let device = self
            .input_device
            .clone()
            .or_else(|| config.input.device.clone());
        let mut choice = Choice {
            mapping: None,
            device,
        };
        match name.as_deref() {
            None => {}
            Some(SIM) => {
                config.input.mode = InputMode::Stick;
                let mut opts = InputOptions::load(config_dir, choice);
                opts.scripted = Some(crate::input::sim::Scripted::new(
                    self.sim_seed,
                    config.pitch_up,
                ));
                return Ok(opts);
            }
            Some("scanning") => config.input.mode = InputMode::Scanning,
            Some("one-axis") => config.input.mode = InputMode::OneAxis,
            Some("stick") => config.input.mode = InputMode::Stick,
            Some(n) => {
                let m = Mapping::load(n, config_dir)?;
                if let Some(mode) = m.mode {
                    config.input.mode = mode;
                }
                if m.matches.is_empty() && choice.device.is_none() {
                    return Err(eyre!(
                        "the input mapping {n} matches no device by itself (it is for a device \
                         that looks like a keyboard or mouse, or whose ids are not known): name \
                         the device with --input-device (`lams devices` lists them)"
                    ));
                }
                choice.mapping = Some(m);
            }
        }
        Ok(InputOptions::load(config_dir, choice))
    }
}

#[derive(Args, Clone)]
pub struct DevicesArgs {
    /// Config file (default: $XDG_CONFIG_HOME/lams/config.toml if it exists).
    #[arg(long, value_name = "PATH")]
    pub config: Option<PathBuf>,
    #[command(flatten)]
    pub input: InputArgs,
    /// Show this device's raw axes and buttons live (like evtest) beside what lams makes of
    /// them, until Ctrl-C: a path, a vendor:product or part of its name.
    #[arg(long, value_name = "DEVICE", conflicts_with = "write_mapping")]
    pub watch: Option<String>,
    /// Write a starting mapping for this device into <config dir>/inputs/ (never over an
    /// existing file), from the axes and buttons it reports.
    #[arg(long, value_name = "DEVICE")]
    pub write_mapping: Option<String>,
}

pub fn run(mut a: DevicesArgs) -> Result<()> {
    let (mut config, config_dir) = load_config(a.config.as_deref())?;
    // The device watched (or written for) is the one a chosen mapping is for.
    if a.input.input_device.is_none() {
        a.input.input_device = a.watch.clone().or_else(|| a.write_mapping.clone());
    }
    let opts = a.input.resolve(&mut config, config_dir.as_deref())?;
    if let Some(d) = &a.watch {
        return watch(&opts, d);
    }
    if let Some(d) = &a.write_mapping {
        return write_mapping(&opts, d, config_dir.as_deref());
    }
    list(&opts)
}

fn list(opts: &InputOptions) -> Result<()> {
    let (seen, problems) = crate::input::devices(opts);
    if seen.is_empty() {
        outln!("No input devices lams can see.");
    }
    for s in &seen {
        let id = &s.identity;
        let gets = match &s.verdict {
            Verdict::Open(m) => format!("mapping {} ({})", m.name, m.description),
            Verdict::Gilrs => "the gamepad (gilrs, the Xbox layout)".to_string(),
            Verdict::None(why) => format!("not used: {why}"),
        };
        let path = if id.path.is_empty() {
            String::new()
        } else {
            format!("  {}", id.path)
        };
        outln!("{} {}{path}  \"{}\"", s.source, id.id(), id.name);
        outln!("    -> {gets}");
    }
    for p in problems {
        outln!("Note: {p}");
    }
    Ok(())
}

#[cfg(feature = "evdev")]
fn find(d: &str) -> Result<crate::input::evdev::Opened> {
    use crate::input::evdev;
    let choice = Choice {
        mapping: None,
        device: Some(d.to_owned()),
    };
    let mut problems = Vec::new();
    for (path, opened) in evdev::scan() {
        match opened {
            Ok(o) if choice.names(&o.identity) => return Ok(o),
            Ok(_) => {}
            Err(e) => problems.push(evdev::cannot_open(&path, &e)),
        }
    }
    let mut msg = format!("no input device is \"{d}\" (`lams devices` lists them)");
    for p in problems {
        msg.push_str(&format!("\n  {p}"));
    }
    Err(eyre!(msg))
}

#[cfg(feature = "evdev")]
fn watch(opts: &InputOptions, d: &str) -> Result<()> {
    use crate::input::codes;
    use crate::input::mapper::Mapper;
    let o = find(d)?;
    let mapping = match (
        &opts.choice.mapping,
        mapping::decide(&opts.mappings, &opts.choice, &o.identity, false),
    ) {
        (Some(m), _) => Some(m.clone()),
        (None, Verdict::Open(m)) => Some(m),
        _ => None,
    };
    outln!(
        "Watching \"{}\" ({}, {}) with {}; Ctrl-C ends.",
        o.identity.name,
        o.identity.id(),
        o.identity.path,
        mapping
            .as_ref()
            .map_or("no mapping".to_string(), |m| format!(
                "the mapping {}",
                m.name
            ))
    );
    for (code, r) in &o.ranges {
        outln!(
            "  {}: {}…{} flat {}",
            codes::describe(codes::EV_ABS, *code),
            r.min,
            r.max,
            r.flat
        );
    }
    let mapper = mapping.map(|m| Mapper::new(m, o.ranges.clone()));
    let start = std::time::Instant::now();
    watch_stream(o.file, mapper, &|_| start.elapsed(), &mut |line| {
        outln!("{line}")
    })?;
    outln!("The device is gone.");
    Ok(())
}

/// `--watch`'s lines for a stream of raw records (a device's file, or a pipe): each event's
/// code name and value beside what the mapper makes of it, and at each report the stick (and
/// the one-axis reading) lams reads. Until the stream ends.
pub fn watch_stream(
    reader: impl std::io::Read,
    mut mapper: Option<crate::input::mapper::Mapper>,
    clock: &dyn Fn(&crate::input::mapper::RawEvent) -> crate::core::Time,
    line: &mut dyn FnMut(String),
) -> std::io::Result<()> {
    use crate::input::codes::{self, EV_SYN, SYN_REPORT};
    use crate::input::mapper::Output;
    let mut reader = crate::input::raw::Reader::new(reader);
    while let Some(batch) = reader.read_batch()? {
        for mut ev in batch {
            ev.time = clock(&ev);
            let said: Vec<String> = mapper
                .as_mut()
                .map(|m| m.feed(ev))
                .unwrap_or_default()
                .into_iter()
                .map(|o| format!("{o:?}"))
                .collect();
            if ev.kind == EV_SYN && ev.code == SYN_REPORT {
                if let Some(m) = mapper.as_mut() {
                    let report: Vec<String> = m
                        .report(ev.time)
                        .into_iter()
                        .map(|o| match o {
                            Output::Stick(s) => format!("stick x {:+.2} y {:+.2}", s.x, s.y),
                            Output::Axis(v) => format!("axis {v:+.2}"),
                            other => format!("{other:?}"),
                        })
                        .collect();
                    line(format!("{:>32}lams: {}", "", report.join(", ")));
                }
                continue;
            }
            line(format!(
                "  {:<20} {:>7}   {}",
                codes::describe(ev.kind, ev.code),
                ev.value,
                said.join(", ")
            ));
        }
    }
    Ok(())
}

#[cfg(feature = "evdev")]
fn write_mapping(_opts: &InputOptions, d: &str, config_dir: Option<&Path>) -> Result<()> {
    let o = find(d)?;
    let dir = config_dir
        .ok_or_else(|| eyre!("no config folder (is HOME set?)"))?
        .join(mapping::USER_DIR);
    let name = slug(&o.identity.name);
    let path = dir.join(format!("{name}.toml"));
    if path.exists() {
        return Err(eyre!(
            "{} exists: lams never writes over a mapping; edit it, or move it away first",
            path.display()
        ));
    }
    let text = mapping::starting_file(&name, &o.identity, &o.keys, &o.abs, &o.rel);
    // Checked before it is written: what lams writes, lams reads.
    mapping::parse(&text, &path.display().to_string(), &name)?;
    std::fs::create_dir_all(&dir)?;
    let mut f = std::fs::OpenOptions::new()
        .write(true)
        .create_new(true)
        .open(&path)
        .map_err(|e| eyre!("cannot write {}: {e}", path.display()))?;
    std::io::Write::write_all(&mut f, text.as_bytes())?;
    outln!(
        "Wrote {}: edit it, then try it: lams run --input {name}",
        path.display()
    );
    Ok(())
}

#[cfg(not(feature = "evdev"))]
fn watch(_opts: &InputOptions, _d: &str) -> Result<()> {
    Err(eyre!(
        "this lams was built without the evdev feature: it cannot read input devices"
    ))
}

#[cfg(not(feature = "evdev"))]
fn write_mapping(_opts: &InputOptions, _d: &str, _config_dir: Option<&Path>) -> Result<()> {
    Err(eyre!(
        "this lams was built without the evdev feature: it cannot read input devices"
    ))
}

/// A mapping name from a device's name: `Generic USB Joystick` → `generic-usb-joystick`.
pub fn slug(name: &str) -> String {
    let mut out = String::new();
    for c in name.chars() {
        if c.is_ascii_alphanumeric() {
            out.push(c.to_ascii_lowercase());
        } else if !out.ends_with('-') && !out.is_empty() {
            out.push('-');
        }
    }
    let out = out.trim_end_matches('-').to_string();
    if out.is_empty() { "device".into() } else { out }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn resolve(
        input: Option<&str>,
        device: Option<&str>,
        config: &mut Config,
    ) -> Result<InputOptions> {
        InputArgs {
            input: input.map(str::to_owned),
            input_device: device.map(str::to_owned),
            sim_seed: 4,
        }
        .resolve(config, None)
    }

    #[test]
    fn input_sim_is_the_scripted_participant_alone_driving_a_stick() {
        let mut c = Config::default();
        c.input.mode = InputMode::Scanning;
        let opts = resolve(Some("sim"), None, &mut c).unwrap();
        assert_eq!(c.input.mode, InputMode::Stick);
        let scripted = opts.scripted.expect("the scripted participant");
        assert_eq!(scripted.seed, 4);
        let opts = resolve(None, None, &mut Config::default()).unwrap();
        assert!(opts.scripted.is_none());
    }

    #[test]
    fn input_sets_the_mode_or_chooses_a_mapping_whose_mode_it_takes() {
        let mut c = Config::default();
        let o = resolve(Some("scanning"), None, &mut c).unwrap();
        assert_eq!(c.input.mode, InputMode::Scanning);
        assert!(o.choice.mapping.is_none());
        let mut c = Config::default();
        resolve(Some("one-axis"), None, &mut c).unwrap();
        assert_eq!(c.input.mode, InputMode::OneAxis);

        let mut c = Config::default();
        let o = resolve(Some("hid-joystick"), None, &mut c).unwrap();
        assert_eq!(c.input.mode, InputMode::Stick);
        assert_eq!(o.choice.mapping.unwrap().name, "hid-joystick");

        let mut c = Config::default();
        let e = resolve(Some("breeze-joystick"), None, &mut c)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--input-device"), "{e}");
        let o = resolve(Some("breeze-pressure"), Some("/dev/input/event4"), &mut c).unwrap();
        assert_eq!(c.input.mode, InputMode::OneAxis);
        assert_eq!(o.choice.device.as_deref(), Some("/dev/input/event4"));

        // The config's [input] stands under the flags.
        let mut c = Config::default();
        c.input.mapping = Some("breeze-mouse".into());
        c.input.device = Some("1234:5678".into());
        let o = resolve(None, None, &mut c).unwrap();
        assert_eq!(c.input.mode, InputMode::Scanning);
        assert_eq!(o.choice.mapping.unwrap().name, "breeze-mouse");
        let o = resolve(Some("xbox"), Some("045e:028e"), &mut c).unwrap();
        assert_eq!(o.choice.mapping.unwrap().name, "xbox");
        assert_eq!(o.choice.device.as_deref(), Some("045e:028e"));

        assert_eq!(
            slug("Microsoft X-Box Adaptive Controller"),
            "microsoft-x-box-adaptive-controller"
        );
        assert_eq!(slug("?!"), "device");
    }
}
