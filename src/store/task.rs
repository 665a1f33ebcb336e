//! Task files: the task's text, its objects, the study layouts, where the arm starts and what
//! counts as success. The study's tasks are built in; a file of the same name in the config
//! dir's `tasks/` overrides one, and any file can be loaded by its path.

use crate::core::pose::Pose;
use crate::core::scene::{Condition, GraspTolerance, Scene, SceneObject};
use crate::core::{Action, Direction, Mode};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};
use toml::Spanned;

/// Where a user finds the format when a file does not parse.
const FORMAT_HELP: &str = "see \"Tasks\" in lams' README";

/// The built-in tasks, by name.
const BUILTINS: [(&str, &str); 2] = [
    (
        "book-storage",
        include_str!("../../tasks/book-storage.toml"),
    ),
    (
        "water-pouring",
        include_str!("../../tasks/water-pouring.toml"),
    ),
];

/// One task of the study, as its file defines it.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    /// Identifies the task (its rule files are kept under it): lower-case letters, digits, '-'.
    pub name: String,
    /// Shown on screen, e.g. "Water pouring".
    pub title: String,
    /// The task text the LLM reads.
    pub description: String,
    pub objects: Vec<ObjectSpec>,
    /// The study layouts, numbered from 0 in file order.
    pub layouts: Vec<Layout>,
    /// Where the end effector starts each trial.
    pub start: Pose,
    /// Gripper position at the start: 0 = open, 1 = closed.
    pub start_gripper: f64,
    pub grasp: GraspTolerance,
    /// All must hold for the task to be done.
    pub success: Vec<Condition>,
    /// The task split by hand into steps, for the heuristic baseline (may be empty).
    pub subtasks: Vec<Subtask>,
    /// How a simulated participant does the task, step by step (may be empty).
    pub plan: Vec<PlanStep>,
}

/// One step of a simulated participant's plan.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "goal", rename_all = "kebab-case", deny_unknown_fields)]
pub enum PlanStep {
    /// Bring the gripper to the object's grasp pose (as the object stands when the step
    /// starts), shifted by `offset_cm` in the base frame; `keep_orientation` keeps the
    /// gripper's orientation instead of taking the object's.
    Reach {
        object: String,
        #[serde(default)]
        offset_cm: [f64; 3],
        #[serde(default)]
        keep_orientation: bool,
    },
    /// Move by `by_cm` (base frame) from where the step starts.
    Move {
        by_cm: [f64; 3],
    },
    /// Turn about the gripper's own axes from where the step starts, in degrees: positive
    /// pitch is up, positive yaw left, positive roll left.
    Turn {
        #[serde(default)]
        pitch_deg: f64,
        #[serde(default)]
        yaw_deg: f64,
        #[serde(default)]
        roll_deg: f64,
    },
    Close,
    Open,
}

/// One step of the task for the heuristic baseline: the mode it needs and the kinematic event
/// that ends it.
#[derive(Debug, Clone, PartialEq)]
pub struct Subtask {
    pub name: String,
    pub mode: Mode,
    /// `None` for the last step: it lasts to the end.
    pub until: Option<SubtaskEnd>,
}

/// What ends a subtask.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "event", rename_all = "kebab-case", deny_unknown_fields)]
pub enum SubtaskEnd {
    /// The gripper closed on the object (any object when none is named).
    Grasp {
        #[serde(default)]
        object: Option<String>,
    },
    /// The gripper opened and let the object go (any object when none is named).
    Release {
        #[serde(default)]
        object: Option<String>,
    },
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSubtask {
    name: String,
    /// up, down, left, right: action names as in `Action`'s kebab-case (move-up, pitch-down,
    /// …); a direction left out does nothing.
    mode: BTreeMap<String, String>,
    #[serde(default)]
    until: Option<SubtaskEnd>,
}

/// An object on the table.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObjectSpec {
    pub name: String,
    pub graspable: bool,
}

/// Where each object stands in one layout: the end-effector pose that grasps it.
#[derive(Debug, Clone, PartialEq)]
pub struct Layout {
    pub poses: BTreeMap<String, Pose>,
}

impl Layout {
    pub fn pose(&self, object: &str) -> Option<&Pose> {
        self.poses.get(object)
    }
}

/// A place in a task file, both counted from 1 (columns in characters).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LineCol {
    pub line: usize,
    pub column: usize,
}

impl LineCol {
    /// The line and column of a byte offset into `text`.
    pub fn of(text: &str, offset: usize) -> LineCol {
        let mut offset = offset.min(text.len());
        while !text.is_char_boundary(offset) {
            offset -= 1;
        }
        let before = &text[..offset];
        let line_start = before.rfind('\n').map_or(0, |i| i + 1);
        LineCol {
            line: before.matches('\n').count() + 1,
            column: before[line_start..].chars().count() + 1,
        }
    }
}

/// ":line:column" after a file name, or nothing when the place is unknown.
struct At(Option<LineCol>);

impl fmt::Display for At {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self.0 {
            Some(LineCol { line, column }) => write!(f, ":{line}:{column}"),
            None => Ok(()),
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum TaskError {
    #[error(
        "cannot read task file {}: {error}; check the path and that the file is readable",
        path.display()
    )]
    Read {
        path: PathBuf,
        error: std::io::Error,
    },
    /// TOML syntax, a value of the wrong type, an unknown or missing key.
    #[error("{origin}{}: {message} ({FORMAT_HELP})", At(*at))]
    Parse {
        origin: String,
        at: Option<LineCol>,
        message: String,
    },
    /// Well-formed TOML that does not make a task; `problem` says what to change.
    #[error("{origin}{}: {problem}", At(*at))]
    Invalid {
        origin: String,
        at: Option<LineCol>,
        problem: String,
    },
    #[error(
        "no task named \"{name}\"{}; the built-in tasks are {}, or give the path of a .toml file",
        searched.as_ref().map(|p| format!(" (there is no {})", p.display())).unwrap_or_default(),
        Task::builtin_names().join(", ")
    )]
    Unknown {
        name: String,
        /// The config-dir file that was looked for.
        searched: Option<PathBuf>,
    },
    #[error(
        "task \"{task}\" has no layout {index}: it has {count} layouts, numbered from 0; \
         choose one of those"
    )]
    NoSuchLayout {
        task: String,
        index: usize,
        count: usize,
    },
}

impl Task {
    /// The names of the tasks built into lams.
    pub fn builtin_names() -> Vec<&'static str> {
        BUILTINS.iter().map(|(name, _)| *name).collect()
    }

    /// Loads a task by name or path. A path (ending in `.toml` or containing a `/`) is read
    /// from disk; a name is `<config_dir>/tasks/<name>.toml` if that exists, else the
    /// built-in task of that name.
    pub fn load(name_or_path: &str, config_dir: Option<&Path>) -> Result<Task, TaskError> {
        let is_path = name_or_path.ends_with(".toml")
            || name_or_path.contains('/')
            || name_or_path.contains(std::path::MAIN_SEPARATOR);
        if is_path {
            return Task::load_file(Path::new(name_or_path));
        }
        let name = name_or_path;
        // Only a valid name is looked up on disk, so a name can never reach outside `tasks/`.
        let searched = config_dir
            .filter(|_| is_task_name(name))
            .map(|dir| dir.join("tasks").join(format!("{name}.toml")));
        if let Some(path) = &searched
            && path.exists()
        {
            let task = Task::load_file(path)?;
            if task.name != name {
                return Err(TaskError::Invalid {
                    origin: path.display().to_string(),
                    at: None,
                    problem: format!(
                        "the file says name = \"{}\" but is looked up as \"{name}\": make the \
                         name and the file name agree",
                        task.name
                    ),
                });
            }
            return Ok(task);
        }
        match BUILTINS.iter().find(|(n, _)| *n == name) {
            Some((_, text)) => Task::parse(text, &format!("built-in tasks/{name}.toml")),
            None => Err(TaskError::Unknown {
                name: name.to_string(),
                searched,
            }),
        }
    }

    /// Reads and parses one task file.
    pub fn load_file(path: &Path) -> Result<Task, TaskError> {
        let text = std::fs::read_to_string(path).map_err(|error| TaskError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        Task::parse(&text, &path.display().to_string())
    }

    /// Parses a task file's text; `origin` names it in errors (usually its path).
    pub fn parse(text: &str, origin: &str) -> Result<Task, TaskError> {
        let raw: RawTask = toml::from_str(text).map_err(|e| TaskError::Parse {
            origin: origin.to_string(),
            at: e.span().map(|s| LineCol::of(text, s.start)),
            message: e.message().trim_end().to_string(),
        })?;
        Check { origin, text }.task(raw)
    }

    /// The scene of one layout (numbered from 0), every object in its place.
    pub fn scene(&self, layout: usize) -> Result<Scene, TaskError> {
        let poses = self.layouts.get(layout).ok_or(TaskError::NoSuchLayout {
            task: self.name.clone(),
            index: layout,
            count: self.layouts.len(),
        })?;
        let objects = self
            .objects
            .iter()
            .map(|o| match poses.pose(&o.name) {
                Some(pose) => Ok(SceneObject::new(o.name.clone(), *pose, o.graspable)),
                None => Err(TaskError::Invalid {
                    origin: format!("task \"{}\"", self.name),
                    at: None,
                    problem: format!("layout {layout} gives no pose for \"{}\": add one", o.name),
                }),
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Scene::new(objects, self.grasp))
    }
}

/// Names key rule files on disk, so they stay plain.
fn is_task_name(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-')
}

/// The file as written, with the places of its parts for validation errors.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTask {
    name: Spanned<String>,
    title: Spanned<String>,
    description: Spanned<String>,
    start: RawStart,
    grasp: Option<Spanned<GraspTolerance>>,
    objects: Spanned<Vec<Spanned<ObjectSpec>>>,
    layouts: Spanned<Vec<Spanned<RawLayout>>>,
    success: Spanned<Vec<Spanned<Condition>>>,
    #[serde(default)]
    subtasks: Vec<Spanned<RawSubtask>>,
    #[serde(default)]
    plan: Vec<Spanned<PlanStep>>,
}

/// Object names keep their places, for "not a declared object".
type RawLayout = BTreeMap<Spanned<String>, Pose>;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStart {
    pose: Pose,
    gripper: Option<Spanned<f64>>,
}

/// Validation of a parsed file against `text`, for line numbers.
struct Check<'a> {
    origin: &'a str,
    text: &'a str,
}

impl Check<'_> {
    fn error(&self, span: Range<usize>, problem: String) -> TaskError {
        TaskError::Invalid {
            origin: self.origin.to_string(),
            at: Some(LineCol::of(self.text, span.start)),
            problem,
        }
    }

    fn task(&self, raw: RawTask) -> Result<Task, TaskError> {
        if !is_task_name(raw.name.get_ref()) {
            return Err(self.error(
                raw.name.span(),
                format!(
                    "name \"{}\" must be lower-case letters, digits and '-' (it names the \
                     task's rule files), e.g. name = \"water-pouring\"",
                    raw.name.get_ref()
                ),
            ));
        }
        for (field, value, what) in [
            (
                "title",
                &raw.title,
                "the title to show, e.g. \"Water pouring\"",
            ),
            (
                "description",
                &raw.description,
                "the task's text as the LLM should read it",
            ),
        ] {
            if value.get_ref().trim().is_empty() {
                return Err(self.error(value.span(), format!("{field} is empty: give {what}")));
            }
        }

        let start_gripper = match raw.start.gripper {
            Some(g) if !(0.0..=1.0).contains(g.get_ref()) => {
                return Err(self.error(
                    g.span(),
                    format!(
                        "start.gripper is {}: it must be from 0 (open) to 1 (closed)",
                        g.get_ref()
                    ),
                ));
            }
            Some(g) => g.into_inner(),
            None => 0.0,
        };

        let grasp = match raw.grasp {
            Some(g) => {
                let tolerance = *g.get_ref();
                self.positive(&g.span(), "grasp.position_cm", tolerance.position_cm, "cm")?;
                self.angle(&g.span(), "grasp.angle_deg", tolerance.angle_deg)?;
                tolerance
            }
            None => GraspTolerance::default(),
        };

        let objects_span = raw.objects.span();
        let objects: Vec<Spanned<ObjectSpec>> = raw.objects.into_inner();
        if objects.is_empty() {
            return Err(self.error(
                objects_span,
                "there are no objects: declare each object on the table in an [[objects]] \
                 table with a name and graspable = true or false"
                    .into(),
            ));
        }
        for (i, o) in objects.iter().enumerate() {
            let name = &o.get_ref().name;
            if name.trim().is_empty() {
                return Err(self.error(o.span(), "an object has an empty name: name it".into()));
            }
            if objects[..i].iter().any(|p| &p.get_ref().name == name) {
                return Err(self.error(
                    o.span(),
                    format!("object \"{name}\" is declared twice: declare each object once"),
                ));
            }
        }
        let objects: Vec<ObjectSpec> = objects.into_iter().map(Spanned::into_inner).collect();
        let names = objects
            .iter()
            .map(|o| format!("\"{}\"", o.name))
            .collect::<Vec<_>>()
            .join(", ");
        let declared = |name: &str| objects.iter().find(|o| o.name == name);

        let layouts_span = raw.layouts.span();
        let raw_layouts = raw.layouts.into_inner();
        if raw_layouts.is_empty() {
            return Err(self.error(
                layouts_span,
                "there are no layouts: add a [[layouts]] table giving each object's pose".into(),
            ));
        }
        let mut layouts = Vec::with_capacity(raw_layouts.len());
        for (index, layout) in raw_layouts.into_iter().enumerate() {
            let span = layout.span();
            let poses = layout.into_inner();
            for key in poses.keys() {
                if declared(key.get_ref()).is_none() {
                    return Err(self.error(
                        key.span(),
                        format!(
                            "layout {index} gives a pose for \"{}\", which is not a declared \
                             object (the objects are {names}): fix the name or declare it in \
                             [[objects]]",
                            key.get_ref()
                        ),
                    ));
                }
            }
            for o in &objects {
                if !poses.keys().any(|k| k.get_ref() == &o.name) {
                    return Err(self.error(
                        span,
                        format!(
                            "layout {index} gives no pose for \"{}\": add {} = [x_cm, y_cm, \
                             z_cm, theta_x, theta_y, theta_z] to it",
                            o.name,
                            toml_key(&o.name)
                        ),
                    ));
                }
            }
            layouts.push(Layout {
                poses: poses
                    .into_iter()
                    .map(|(k, v)| (k.into_inner(), v))
                    .collect(),
            });
        }

        let success_span = raw.success.span();
        let raw_success = raw.success.into_inner();
        if raw_success.is_empty() {
            return Err(self.error(
                success_span,
                "there are no success conditions: add [[success]] tables (kinds: held, \
                 released, detached, over, tilted, at), or the task would count as done at once"
                    .into(),
            ));
        }
        let mut success = Vec::with_capacity(raw_success.len());
        for (index, condition) in raw_success.into_iter().enumerate() {
            let span = condition.span();
            let c = condition.into_inner();
            let which = format!("success condition {index} ({})", c.kind());
            let named = c.objects();
            for name in &named {
                if declared(name).is_none() {
                    return Err(self.error(
                        span.clone(),
                        format!(
                            "{which} names \"{name}\", which is not a declared object (the \
                             objects are {names}): fix the name"
                        ),
                    ));
                }
            }
            if named.len() == 2 && named[0] == named[1] {
                return Err(self.error(
                    span,
                    format!(
                        "{which} relates \"{}\" to itself: name two different objects",
                        named[0]
                    ),
                ));
            }
            match &c {
                Condition::Held { object } | Condition::Released { object }
                    if declared(object).is_some_and(|o| !o.graspable) =>
                {
                    return Err(self.error(
                        span,
                        format!(
                            "{which} is about \"{object}\", which is not graspable, so it is \
                             never held: name a graspable object or make it graspable"
                        ),
                    ));
                }
                Condition::Detached { min_cm, .. } => {
                    self.positive(&span, &format!("{which}: min_cm"), *min_cm, "cm")?
                }
                Condition::Over {
                    radius_cm,
                    min_height_cm,
                    ..
                } => {
                    self.positive(&span, &format!("{which}: radius_cm"), *radius_cm, "cm")?;
                    if !min_height_cm.is_finite() {
                        return Err(self.error(
                            span,
                            format!("{which}: min_height_cm must be a number of cm"),
                        ));
                    }
                }
                Condition::Tilted { min_deg, .. } => {
                    self.angle(&span, &format!("{which}: min_deg"), *min_deg)?
                }
                Condition::At {
                    position_cm,
                    angle_deg,
                    ..
                } => {
                    self.positive(&span, &format!("{which}: position_cm"), *position_cm, "cm")?;
                    self.angle(&span, &format!("{which}: angle_deg"), *angle_deg)?;
                }
                _ => {}
            }
            success.push(c);
        }

        let mut subtasks = Vec::with_capacity(raw.subtasks.len());
        let count = raw.subtasks.len();
        for (index, st) in raw.subtasks.into_iter().enumerate() {
            let span = st.span();
            let st = st.into_inner();
            let which = format!("subtask {index} (\"{}\")", st.name);
            let mut mode = Mode([None; 4]);
            for (key, action) in &st.mode {
                let Some(d) = Direction::ALL.into_iter().find(|d| d.name() == key) else {
                    return Err(self.error(
                        span,
                        format!(
                            "{which}: mode has \"{key}\"; the directions are up, down, left, right"
                        ),
                    ));
                };
                let a = Action::from_label(action).filter(|a| a.direction() == d);
                let Some(a) = a else {
                    let options: Vec<String> = d
                        .group()
                        .iter()
                        .map(|a| a.label().to_lowercase().replace(' ', "-"))
                        .collect();
                    return Err(self.error(
                        span,
                        format!(
                            "{which}: \"{action}\" is not an action of the {key} direction; \
                             its actions are {}",
                            options.join(", ")
                        ),
                    ));
                };
                mode.set(d, Some(a));
            }
            match &st.until {
                Some(
                    SubtaskEnd::Grasp { object: Some(o) } | SubtaskEnd::Release { object: Some(o) },
                ) if declared(o).is_none() => {
                    return Err(self.error(
                        span,
                        format!("{which} ends on \"{o}\", which is not a declared object (the objects are {names})"),
                    ));
                }
                None if index + 1 < count => {
                    return Err(self.error(
                        span,
                        format!(
                            "{which} has no `until`: only the last subtask may last to the end"
                        ),
                    ));
                }
                _ => {}
            }
            subtasks.push(Subtask {
                name: st.name,
                mode,
                until: st.until,
            });
        }

        let mut plan = Vec::with_capacity(raw.plan.len());
        for (index, step) in raw.plan.into_iter().enumerate() {
            let span = step.span();
            let step = step.into_inner();
            if let PlanStep::Reach { object, .. } = &step
                && declared(object).is_none()
            {
                return Err(self.error(
                    span,
                    format!("plan step {index} reaches for \"{object}\", which is not a declared object (the objects are {names})"),
                ));
            }
            let numbers: Vec<f64> = match &step {
                PlanStep::Reach { offset_cm, .. } => offset_cm.to_vec(),
                PlanStep::Move { by_cm } => by_cm.to_vec(),
                PlanStep::Turn {
                    pitch_deg,
                    yaw_deg,
                    roll_deg,
                } => vec![*pitch_deg, *yaw_deg, *roll_deg],
                PlanStep::Close | PlanStep::Open => vec![],
            };
            if numbers.iter().any(|v| !v.is_finite()) {
                return Err(self.error(
                    span,
                    format!("plan step {index}: its numbers must be finite"),
                ));
            }
            plan.push(step);
        }

        Ok(Task {
            name: raw.name.into_inner(),
            title: raw.title.into_inner(),
            description: raw.description.into_inner(),
            objects,
            layouts,
            start: raw.start.pose,
            start_gripper,
            grasp,
            success,
            subtasks,
            plan,
        })
    }

    fn positive(
        &self,
        span: &Range<usize>,
        what: &str,
        v: f64,
        unit: &str,
    ) -> Result<(), TaskError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(self.error(
                span.clone(),
                format!("{what} is {v}: it must be a positive number of {unit}"),
            ))
        }
    }

    fn angle(&self, span: &Range<usize>, what: &str, v: f64) -> Result<(), TaskError> {
        if v > 0.0 && v <= 180.0 {
            Ok(())
        } else {
            Err(self.error(
                span.clone(),
                format!("{what} is {v}: it must be an angle above 0 and at most 180 degrees"),
            ))
        }
    }
}

/// An object name as a TOML key: bare if it can be, quoted otherwise ("bottle cap").
fn toml_key(name: &str) -> String {
    if name
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        name.to_string()
    } else {
        format!("{name:?}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_col_counts_lines_and_characters() {
        let text = "a = 1\nbé = 2\n";
        assert_eq!(LineCol::of(text, 0), LineCol { line: 1, column: 1 });
        assert_eq!(LineCol::of(text, 6), LineCol { line: 2, column: 1 });
        // 'é' is two bytes but one column.
        assert_eq!(LineCol::of(text, 9), LineCol { line: 2, column: 3 });
        // Inside a character or past the end still gives a place.
        assert_eq!(LineCol::of(text, 8), LineCol { line: 2, column: 2 });
        assert_eq!(LineCol::of(text, 999), LineCol { line: 3, column: 1 });
    }

    #[test]
    fn task_names_stay_plain() {
        assert!(is_task_name("water-pouring"));
        assert!(!is_task_name("../etc"));
        assert!(!is_task_name("Water"));
        assert!(!is_task_name(""));
    }
}
