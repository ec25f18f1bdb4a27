use clap::Parser;

fn main() -> std::process::ExitCode {
    let cli = crossinstruct::cli::Cli::parse();
    match crossinstruct::cli::run(cli) {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
