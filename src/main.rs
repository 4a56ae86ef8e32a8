//! The `gustpilot` command line: parse, set up logging, dispatch, print the error chain, set the exit
//! code. Each command lives in `cli/`.

use std::process::ExitCode;

use clap::Parser;

mod cli;

fn main() -> ExitCode {
    cli::default_sigpipe();
    let args = cli::Cli::parse();
    cli::init_logging(args.log.as_deref(), args.command.default_log());
    let result = match args.command {
        cli::Cmd::Simulate(args) => cli::simulate::simulate(args),
        cli::Cmd::Sim(args) => cli::sim::sim_vehicle(args),
        cli::Cmd::Eval(args) => cli::eval::run(args.into()),
        cli::Cmd::Demo(args) => cli::demo::demo(args),
        cli::Cmd::Train(args) => cli::train::train(args),
        cli::Cmd::Export(args) => cli::train::export(args),
        cli::Cmd::PoleSearch(args) => cli::pole_search::pole_search(args),
        cli::Cmd::Headroom(args) => cli::headroom::headroom(args),
        cli::Cmd::Fly(args) => cli::fly::fly(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            // `fly`'s failures have their own exit codes (2 no heartbeat, 3 refused, 4 link lost).
            e.downcast_ref::<gustpilot::flight::fly::FlyError>()
                .map_or(ExitCode::FAILURE, |f| ExitCode::from(f.exit_code()))
        }
    }
}
